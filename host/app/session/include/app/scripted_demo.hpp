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

// The demonstrator from whatever state the world is in when it is started or resumed (the
// expert a DAgger loop hands the robot to). Where the hands hold what the task's plan has them
// hold once they have lifted it, it goes on with the plan from there; otherwise each hand puts
// down what it holds and backs off (sim::plan_release), and the task's plan from where the
// objects then lie follows (sim::plan_demo), with its closed-loop alignments. A plan that ends
// short of the task is tried again so from where things are then (twice at most); a pause while
// something comes to rest (DemoPlan::settle, 12 at most) is no try; finished at the end of the
// last plan and its tail.
class RecoveringDemo final : public host::Controller {
 public:
  RecoveringDemo(const sim::World& world, double period_s, double tail_s);  // throws sim::SimError
  ~RecoveringDemo() override;
  const char* name() const noexcept override { return "demonstrator"; }
  void start(const host::TickInput& first) override;
  void resume(const host::TickInput& now) noexcept override;
  bool decide(const host::TickInput& in, host::Command& out) noexcept override;
  bool finished() const noexcept override { return phase_ == Phase::kDone; }
  bool releasing() const noexcept { return phase_ == Phase::kRelease; }
  int takeovers() const noexcept { return takeovers_; }
  int continued() const noexcept { return continued_; }  // takeovers that went on with the plan

 private:
  enum class Phase : std::uint8_t { kRelease, kTask, kDone };
  void begin(const host::TickInput& now);
  void play(const host::TickInput& now, sim::DemoPlan plan, double from_s, Phase phase);
  const sim::World& world_;
  double period_s_, tail_s_;
  sim::DemoPlan plan_;
  std::unique_ptr<host::WaypointController> script_;
  std::vector<std::array<double, 3>> shifts_;
  std::int64_t from_tick_ = 0;
  double from_s_ = 0;  // the plan's time at from_tick_
  Phase phase_ = Phase::kDone;
  double tail_of(const sim::DemoPlan& plan, Phase phase) const noexcept {
    return phase == Phase::kRelease || plan.settle || plan.step ? 0.0 : tail_s_;
  }
  int takeovers_ = 0, continued_ = 0, retries_ = 0, waits_ = 0;
  static constexpr int kRetries = 2;  // plans tried again after the first falls short
  // Re-plans that are no try, per takeover: settle pauses (0.4 s each: 20 s, what a ball takes at
  // its slowest, 0.5 cm/s, to roll out of a tube lying on the table), steps and replan_if's.
  static constexpr int kWaits = 50;
};

}  // namespace avaloha::app
