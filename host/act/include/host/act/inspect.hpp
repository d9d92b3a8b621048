// Looking into an ACT checkpoint without the host loop: one recorded observation through the
// policy (the raw chunk, no guard), and what a checkpoint folder holds.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/act/policy.hpp"

namespace avaloha::act {

// The observation of tick `tick` of an episode file as the policy takes it: qpos as the state,
// the policy's cameras resized to its input (as training resizes them), and the recorded actions
// of the ticks the chunk covers (fewer rows near the end). Throws std::runtime_error naming the
// file and what does not fit (tick out of range, a camera not recorded, a joint count).
struct RecordedObservation {
  std::vector<float> state;
  std::vector<std::vector<std::uint8_t>> frames;  // per policy camera, H x W x 3
  std::vector<float> recorded_actions;            // rows x action_dim
  int recorded_rows = 0;
};
RecordedObservation observation_from_episode(const std::string& episode, const ActConfig& config,
                                             std::int64_t tick);

// A checkpoint folder described: config, cameras, statistics (name, shape, from which pipeline),
// pipeline steps, parameter count, and whether LeRobot can load it (and why not). Loads the
// policy, so everything that `avaloha run` would refuse is refused here the same way.
nlohmann::json describe_checkpoint(const std::string& dir);

}  // namespace avaloha::act
