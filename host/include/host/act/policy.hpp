// ACT (Action Chunking with Transformers) as LeRobot builds it: the configuration, the
// normalisation statistics, and a policy that predicts action chunks from camera frames and the
// joint state; saved and loaded in LeRobot's checkpoint layout. Torch stays behind this header.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "hal/robot.hpp"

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

// The model presets of `avaloha train`: "lerobot" (LeRobot's defaults, the paper's model),
// "compact" (d 256 on torchvision's ResNet-18: LeRobot loads it), "small" (the documented CPU
// recipe: the same transformer on a ResNet-18 at width 32, avaloha only) and "tiny" (tests,
// avaloha only). Throws std::invalid_argument.
ActConfig preset(const std::string& name);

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

class ActPolicy {
 public:
  // A new model (weights from `seed`), or a backbone from a safetensors file of torchvision's
  // resnet18 names (with or without "model.backbone." in front).
  static ActPolicy create(const ActConfig& config, const NormStats& stats, std::uint64_t seed,
                          const std::string& backbone_weights = "");
  // A checkpoint folder: ours or LeRobot's `pretrained_model/` (config.json, model.safetensors,
  // normalisation in the processor files or, for LeRobot <= 0.3, inside the model). Throws
  // std::runtime_error naming the first missing, unexpected or mis-shaped tensor.
  static ActPolicy load(const std::string& dir);
  // Writes config.json, model.safetensors, the processor pipelines (policy_preprocessor.json,
  // policy_postprocessor.json) with their state files, and avaloha.json (what LeRobot's config
  // does not carry: backbone width and norm). A model LeRobot cannot build (a backbone narrower
  // than torchvision's ResNet-18) gets "type": "avaloha_act" so LeRobot refuses it by name.
  void save(const std::string& dir) const;
  // Whether LeRobot's ACTPolicy can build this model (empty) or why not.
  std::string lerobot_incompatibility() const;

  ActPolicy(ActPolicy&&) noexcept;
  ActPolicy& operator=(ActPolicy&&) noexcept;
  ~ActPolicy();

  const ActConfig& config() const noexcept;
  const NormStats& stats() const noexcept;
  std::int64_t parameter_count() const;  // trainable ones, as LeRobot counts them

  // One chunk from raw joint values (state_dim) and one RGB frame per camera in config order, of
  // the configured size: chunk_size x action_dim raw actions, row-major. Throws
  // std::invalid_argument for a wrong state size, camera count or frame size.
  std::vector<float> predict_chunk(std::span<const float> state,
                                   std::span<const hal::FrameView> frames) const;
  // The same chunk before unnormalisation (what the model outputs) and after.
  struct Chunk {
    std::vector<float> normalised, actions;
  };
  Chunk predict(std::span<const float> state, std::span<const hal::FrameView> frames) const;
  // Which computation predict uses: the inference plan (batch norm folded into the convolutions
  // at load, every camera through the backbone as one batch, the constant tokens and decoder
  // queries computed once; the default) or the training module's forward, as LeRobot runs it.
  // Both give the same chunk to ~1e-5.
  void set_inference_plan(bool on);

  // How chunks are played at run time: n_action_steps per inference, or temporal ensembling
  // (then n_action_steps must be 1). Throws std::invalid_argument when inconsistent.
  void set_execution(int n_action_steps, std::optional<double> temporal_ensemble_coeff);

  // Sets torch's intra-op threads (it defaults to 1).
  static void set_threads(int n);

  struct Impl;
  Impl& impl() noexcept { return *impl_; }
  const Impl& impl() const noexcept { return *impl_; }

 private:
  explicit ActPolicy(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// LeRobot's camera configurations of the paper: AV = both ZED eyes, Static = overhead + worm's
// eye, Wrist = both wrist cameras; "AV+Static" etc. combine them. Throws std::invalid_argument.
std::vector<std::string> cameras_of_configuration(const std::string& name);
// Whether the configuration uses the 3-arm data (21 joints) or the 2-arm re-render (14).
bool configuration_uses_av(const std::string& name);

}  // namespace avaloha::act
