// ACT (Action Chunking with Transformers) as LeRobot builds it: the model presets, and a policy
// that predicts action chunks from camera frames and the joint state; saved and loaded in
// LeRobot's checkpoint layout (its configuration and statistics: host/act/act_config.hpp). Torch
// stays behind this header.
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
#include "host/act/act_config.hpp"

namespace avaloha::act {

// The model presets of `avaloha train`: "lerobot" (LeRobot's defaults, the paper's model),
// "compact" (d 256 on torchvision's ResNet-18: LeRobot loads it), "small" (the documented CPU
// recipe: the same transformer on a ResNet-18 at width 32, avaloha only) and "tiny" (tests,
// avaloha only). Throws std::invalid_argument.
ActConfig preset(const std::string& name);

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

}  // namespace avaloha::act
