// Scripted demonstrations as sessions: the task's plan from the world's start played as waypoints
// with the plan's closed-loop alignments (object poses from the in-process world), and one
// demonstration run and recorded (`avaloha collect`, `demo`, `replay`'s reference).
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

struct EpisodeRequest {
  std::string task;
  std::uint64_t seed = 0;
  int width = 0, height = 0;  // 0: no cameras
  int compression = 1;
  std::string episode_path;  // empty: not recorded
  double tail_s = 1.0;       // held after the last waypoint, so the stage settles
  double max_step = 0.25;
  double position_integral = 0.1;   // the IK stage's sag compensation (KinSolver)
  bool manipulator_dls = false;     // the paper's cost-function IK for the manipulators
  double forearm_roll_limit = 0.6;  // rad, for the IK of a scripted top-down grasp
  const std::atomic<bool>* stop = nullptr;
};

struct EpisodeResult {
  std::uint64_t seed = 0;
  std::int64_t ticks = 0;
  std::string stop, why;
  int final_stage = 0, best_stage = 0, max_stage = 0;
  bool success = false;     // the full stage at the last step
  bool completed = false;   // the script ran to its end (not stopped, no fault)
  bool saved = false;       // the episode file got its final name
  std::vector<int> stages;  // per tick
  std::int64_t ik_failures = 0;
  std::vector<std::string> joint_names;
  std::vector<std::pair<std::string, std::array<double, 3>>> objects_end;  // where they ended
  double physics_s = 0, render_s = 0, write_s = 0, wall_s = 0;
  host::LoopTiming timing;
  host::SafetyCounters safety;
};

// The run config of one scripted demonstration (backend sim, controller scripted).
struct RunConfig;
RunConfig scripted_run_config(const EpisodeRequest& request);
// Throws sim::SimError (no demonstrator, a bad model) and ConfigError (the episode file).
EpisodeResult run_scripted_episode(const EpisodeRequest& request);

}  // namespace avaloha::app
