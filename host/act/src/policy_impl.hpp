// The policy's insides (torch): shared by the policy, the trainer and the tests of avaloha::act.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/act/lerobot_config.hpp"
#include "host/act/policy.hpp"
#include "inference_plan.hpp"
#include "modules.hpp"

namespace avaloha::act {

struct ActPolicy::Impl {
  ActConfig config;
  NormStats stats;
  detail::ActModel model{nullptr};
  torch::Tensor state_mean, state_std, action_mean, action_std;
  std::vector<torch::Tensor> image_mean, image_std;  // (1,3,1,1) per camera, config order

  // Built at the first predict from the weights of then; a trainer that changes them resets it.
  bool use_plan = true;
  mutable std::unique_ptr<detail::InferencePlan> plan;
  mutable std::mutex plan_mutex;

  void refresh_stat_tensors();
  void invalidate_plan() {
    std::lock_guard lock(plan_mutex);
    plan.reset();
  }
  // uint8 HWC RGB -> normalised (1,3,H,W).
  torch::Tensor normalise_frame(const hal::FrameView& f, std::size_t camera) const;
};

void check_stats(const ActConfig& c, const NormStats& s, const std::string& where);

}  // namespace avaloha::act
