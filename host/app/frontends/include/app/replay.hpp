// An episode's recorded actions replayed on the simulation from its task and seed: does it reach
// the stage it recorded? (`avaloha replay --check`.)
#pragma once

#include <string>

#include "host/episode_reader.hpp"
#include "host/loop.hpp"

namespace avaloha::app {

struct ReplayResult {
  host::StopReason stop = host::StopReason::kStartFailed;
  int final_stage = 0, best_stage = 0, recorded_stage = -1;
  bool matches = false;  // the final stage is the recorded one
};

// Throws ConfigError naming the episode (no task, a scene with another number of joints).
ReplayResult replay_episode(const host::EpisodeReader& episode, const std::string& path);

}  // namespace avaloha::app
