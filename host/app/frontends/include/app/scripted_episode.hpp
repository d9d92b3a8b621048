// One scripted demonstration run and recorded as a session (`avaloha collect`, `demo`, `replay`'s
// reference): what it is asked and what it did.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "app/run_config.hpp"
#include "host/loop.hpp"

namespace avaloha::app {

struct EpisodeRequest {
  std::string task;
  std::uint64_t seed = 0;
  int width = 0, height = 0;  // 0: no cameras
  int compression = 1;
  std::string episode_path;  // empty: not recorded
  // lerobot: episode_path is the dataset folder the episode is appended to (only if kept).
  RecordFormat format = RecordFormat::kHdf5;
  std::string codec = "h264", task_text;
  bool keep_failed = true;
  double tail_s = 1.0;  // held after the last waypoint, so the stage settles
  double max_step = 0.25;
  double position_integral = 0.1;   // the IK stage's sag compensation (KinSolver)
  bool manipulator_dls = false;     // the paper's cost-function IK for the manipulators
  double forearm_roll_limit = 0.6;  // rad, for the IK of a scripted top-down grasp
  const std::atomic<bool>* stop = nullptr;
  // DAgger (collect --dagger): `driver` drives (an ACT checkpoint; empty: the hold controller,
  // which makes the demonstrator do it all) and the demonstrator takes over on the rule; the
  // episode is at most `max_ticks` long.
  std::optional<DaggerConfig> dagger;
  std::string driver;
  std::int64_t max_ticks = 1500;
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
  nlohmann::json dagger;  // DAgger: the session report's "dagger" block; null otherwise
};

// The run config of one scripted demonstration (backend sim, controller scripted), or with
// `dagger` of one DAgger episode (the driver's type with controller.dagger).
struct RunConfig;
RunConfig scripted_run_config(const EpisodeRequest& request);
// Throws sim::SimError (no demonstrator, a bad model) and ConfigError (the episode file).
EpisodeResult run_scripted_episode(const EpisodeRequest& request);

}  // namespace avaloha::app
