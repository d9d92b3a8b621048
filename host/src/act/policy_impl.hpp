// The policy's insides (torch): shared by the policy, the trainer and the tests of avaloha::act.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/act/lerobot_config.hpp"
#include "host/act/policy.hpp"
#include "modules.hpp"

namespace avaloha::act {

struct ActPolicy::Impl {
  ActConfig config;
  NormStats stats;
  detail::ActModel model{nullptr};
  torch::Tensor state_mean, state_std, action_mean, action_std;
  std::vector<torch::Tensor> image_mean, image_std;  // (1,3,1,1) per camera, config order

  void refresh_stat_tensors();
  // uint8 HWC RGB -> normalised (1,3,H,W).
  torch::Tensor normalise_frame(const hal::FrameView& f, std::size_t camera) const;
};

void check_stats(const ActConfig& c, const NormStats& s, const std::string& where);

}  // namespace avaloha::act
