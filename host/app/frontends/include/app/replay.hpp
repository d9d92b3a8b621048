// An episode's recorded actions replayed on the simulation from its task and seed: does it reach
// the stage it recorded? (`avaloha replay --check`.)
#pragma once

#include <cstdint>
#include <string>
#include <vector>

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

// The same for actions from anywhere (a LeRobot dataset's episode): `actions` rows x joints,
// replayed on `task` from `seed`; recorded_stage is the caller's to fill. `where` names the
// episode in errors.
ReplayResult replay_actions(const std::string& task, std::uint64_t seed,
                            const std::vector<double>& actions, int joints,
                            const std::string& where);

}  // namespace avaloha::app
