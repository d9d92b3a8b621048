// ACT's modules in libtorch, named as LeRobot names them (a checkpoint's keys are these names with
// "model." in front): ResNet-18 backbone, post-norm transformer encoder / decoder, CVAE encoder,
// sinusoidal position embeddings, projections, action head. Internal to avaloha::act.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "host/act/policy.hpp"

namespace avaloha::act::detail {

// BatchNorm2d whose eval-mode formula is FrozenBatchNorm2d's; frozen: never trained, always eval.
struct BasicBlockImpl : torch::nn::Module {
  BasicBlockImpl(int in, int out, int stride, bool frozen);
  torch::Tensor forward(torch::Tensor x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(BasicBlock);

struct ResNet18Impl : torch::nn::Module {
  ResNet18Impl(int width, bool frozen_norm);
  torch::Tensor forward(torch::Tensor x);  // (B,3,H,W) -> (B,8w,H/32,W/32)
  void train(bool on) override;
  int out_channels() const { return 8 * width_; }
  torch::nn::Conv2d conv1{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr};
  torch::nn::Sequential layer1{nullptr}, layer2{nullptr}, layer3{nullptr}, layer4{nullptr};

 private:
  int width_;
  bool frozen_;
};
TORCH_MODULE(ResNet18);

struct EncoderLayerImpl : torch::nn::Module {
  explicit EncoderLayerImpl(const ActConfig& c);
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& pos, const torch::Tensor& pad_mask);
  torch::nn::MultiheadAttention self_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  torch::nn::Dropout dropout{nullptr}, dropout1{nullptr}, dropout2{nullptr};
  bool pre_norm;
  std::string activation;
};
TORCH_MODULE(EncoderLayer);

struct EncoderImpl : torch::nn::Module {
  EncoderImpl(const ActConfig& c, int layers);
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& pos, const torch::Tensor& pad_mask);
  torch::nn::ModuleList layers{nullptr};
  torch::nn::LayerNorm norm{nullptr};  // only with pre_norm (LeRobot: Identity otherwise)
};
TORCH_MODULE(Encoder);

struct DecoderLayerImpl : torch::nn::Module {
  explicit DecoderLayerImpl(const ActConfig& c);
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& memory, const torch::Tensor& mem_pos,
                        const torch::Tensor& query_pos);
  torch::nn::MultiheadAttention self_attn{nullptr}, multihead_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr};
  torch::nn::Dropout dropout{nullptr}, dropout1{nullptr}, dropout2{nullptr}, dropout3{nullptr};
  bool pre_norm;
  std::string activation;
};
TORCH_MODULE(DecoderLayer);

struct DecoderImpl : torch::nn::Module {
  explicit DecoderImpl(const ActConfig& c);
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& memory, const torch::Tensor& mem_pos,
                        const torch::Tensor& query_pos);
  torch::nn::ModuleList layers{nullptr};
  torch::nn::LayerNorm norm{nullptr};
};
TORCH_MODULE(Decoder);

struct ActOutput {
  torch::Tensor actions;           // (B, chunk, A), normalised
  torch::Tensor mu, log_sigma_x2;  // (B, latent) when the CVAE ran, else undefined
};

// LeRobot's `ACT` module.
struct ActModelImpl : torch::nn::Module {
  explicit ActModelImpl(const ActConfig& c);
  // state (B,S) and images (B,3,H,W) per camera, normalised; actions (B,chunk,A) + is_pad (B,chunk)
  // only in training with the VAE.
  // `noise`: the CVAE's standard normal draw (B, latent); drawn here when not given (a trainer
  // with several ranks hands each its rows of the global batch's draw).
  ActOutput forward(const torch::Tensor& state, const std::vector<torch::Tensor>& images,
                    const torch::Tensor& actions = {}, const torch::Tensor& is_pad = {},
                    const torch::Tensor& noise = {});
  // Every tensor of the state dict (parameters and buffers, no num_batches_tracked), by name.
  std::vector<std::pair<std::string, torch::Tensor>> state_tensors();

  ActConfig config;
  ResNet18 backbone{nullptr};
  Encoder encoder{nullptr}, vae_encoder{nullptr};
  Decoder decoder{nullptr};
  torch::nn::Embedding vae_encoder_cls_embed{nullptr}, encoder_1d_feature_pos_embed{nullptr},
      decoder_pos_embed{nullptr};
  torch::nn::Linear vae_encoder_robot_state_input_proj{nullptr},
      vae_encoder_action_input_proj{nullptr}, vae_encoder_latent_output_proj{nullptr},
      encoder_robot_state_input_proj{nullptr}, encoder_latent_input_proj{nullptr},
      action_head{nullptr};
  torch::nn::Conv2d encoder_img_feat_input_proj{nullptr};
  torch::Tensor vae_encoder_pos_enc;  // buffer (1, chunk + 2, D)
};
TORCH_MODULE(ActModel);

// LeRobot's 2-D sinusoid of a (B,C,H,W) feature map: (1, dim, H, W), [y half, x half].
torch::Tensor sinusoid_2d(int dim, int h, int w);
// The 1-D sinusoid table (positions x dim), computed in double, returned float.
torch::Tensor sinusoid_1d(int positions, int dim);

// L1 over valid steps (LeRobot HEAD: divided by the valid elements) + kl_weight * KL.
struct Loss {
  torch::Tensor total, l1, kl;
};
// `weight` (B, S; optional): each step's share in the L1 (padding's is 0 whatever it says).
Loss act_loss(const ActOutput& out, const torch::Tensor& target, const torch::Tensor& is_pad,
              double kl_weight, const torch::Tensor& weight = {});

}  // namespace avaloha::act::detail
