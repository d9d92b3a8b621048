// The task's demonstrator as a controller: its plan from the world's start played as waypoints
// with the plan's closed-loop alignments (object poses from the in-process world).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "sim/scripted.hpp"
#include "sim/world.hpp"

namespace avaloha::app {

std::vector<std::vector<host::Waypoint>> waypoints_of(const sim::DemoPlan& plan);

// The demonstrator of the world's task from its current start: owns the waypoints; its controller
// (named "scripted") plays them and shifts a holding hand until the objects line up.
class ScriptedDemo {
 public:
  ScriptedDemo(const sim::World& world, double period_s, double tail_s);  // throws sim::SimError
  ~ScriptedDemo();
  std::unique_ptr<host::Controller> make_controller();
  // Ticks the plan takes, with its tail and a margin.
  std::size_t max_ticks() const noexcept;
  const sim::DemoPlan& plan() const noexcept { return plan_; }

 private:
  const sim::World& world_;
  sim::DemoPlan plan_;
  double period_s_, tail_s_;
  host::WaypointController script_;
};

}  // namespace avaloha::app
