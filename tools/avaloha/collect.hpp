// Scripted episodes for `avaloha collect`, `replay` and `demo`: run one demonstration in the host
// loop on the in-process simulation and say what it reached.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "sim/scripted.hpp"

namespace avaloha::cli {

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

std::vector<std::vector<host::Waypoint>> waypoints_of(const sim::DemoPlan& plan);
// Throws sim::SimError (no demonstrator, a bad model) and std::runtime_error (the episode file).
EpisodeResult run_scripted_episode(const EpisodeRequest& request);

}  // namespace avaloha::cli
