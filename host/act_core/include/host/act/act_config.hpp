// ACT's configuration as LeRobot's fields, its normalisation statistics, and the paper's camera
// configurations: torch-free (avaloha::act_core), read by config.json's reader, the sweeps and the
// policy.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace avaloha::act {

struct ActConfig {
  int state_dim = 21, action_dim = 21;
  int chunk_size = 50, n_action_steps = 50;
  int dim_model = 512, n_heads = 8, dim_feedforward = 3200;
  int n_encoder_layers = 4, n_decoder_layers = 1, n_vae_encoder_layers = 4, latent_dim = 32;
  double dropout = 0.1, kl_weight = 10.0;
  bool use_vae = true, pre_norm = false;
  std::string feedforward_activation = "relu";
  // ResNet-18's first-stage channels: 64 is torchvision's (and every LeRobot checkpoint's);
  // smaller widths are for training on a CPU.
  int backbone_width = 64;
  // FrozenBatchNorm2d as LeRobot (weights from a checkpoint or a file); false: batch norm that
  // learns, for a backbone trained from scratch. Saved the same way either way.
  bool frozen_backbone_norm = true;
  std::vector<std::string> cameras;  // camera names; features "observation.images.<name>"
  int image_height = 480, image_width = 640;
  std::optional<double> temporal_ensemble_coeff;  // LeRobot's; needs n_action_steps == 1
  double lr = 1e-5, lr_backbone = 1e-5, weight_decay = 1e-4;

  // Throws std::invalid_argument naming the field that is out of range or inconsistent.
  void validate() const;
};

// MEAN_STD statistics of the state, the action and each camera (per channel; ImageNet by default).
// The action's are the postprocessor's (what LeRobot unnormalises with).
struct NormStats {
  std::vector<float> state_mean, state_std, action_mean, action_std;
  std::map<std::string, std::array<float, 3>> image_mean, image_std;
  // Every other statistic, "<feature>.<stat>" (min, max, count, q01, ...): not used to normalise,
  // kept so that a checkpoint written back holds what it was given, as LeRobot's does.
  struct Extra {
    std::vector<std::int64_t> shape;
    std::vector<float> values;
  };
  std::map<std::string, Extra> extra;
  double eps = 1e-8;  // the normaliser's (x - mean) / (std + eps)
  static NormStats imagenet_images(const std::vector<std::string>& cameras);
};

// LeRobot's camera configurations of the paper: AV = both ZED eyes, Static = overhead + worm's
// eye, Wrist = both wrist cameras; "AV+Static" etc. combine them. Throws std::invalid_argument.
std::vector<std::string> cameras_of_configuration(const std::string& name);
// Whether the configuration uses the 3-arm data (21 joints) or the 2-arm re-render (14).
bool configuration_uses_av(const std::string& name);

}  // namespace avaloha::act
