// ACT inference with what is constant taken out of the tick: batch norm folded into the
// convolutions (oneDNN-prepacked weights where libtorch has oneDNN), every camera through the
// backbone as one batch, the latent token, the position embeddings and the first decoder layer's
// self-attention and cross-attention queries computed once. Internal to avaloha::act.
#pragma once

#include <torch/torch.h>

#include <mutex>
#include <optional>
#include <span>
#include <vector>

#include "hal/robot.hpp"
#include "modules.hpp"

namespace avaloha::act::detail {

class InferencePlan {
 public:
  // Reads the model's weights (eval-mode batch norm) and the normalisation of each camera:
  // pixel -> (pixel / 255 - mean) / (std + eps).
  InferencePlan(ActModelImpl& model, const std::vector<std::array<float, 3>>& image_mean,
                const std::vector<std::array<float, 3>>& image_std, double eps);

  // Normalised state (state_dim) and one RGB frame per camera of the model's size -> normalised
  // actions (chunk, action_dim), contiguous.
  torch::Tensor forward(std::span<const float> state_normalised,
                        std::span<const hal::FrameView> frames);

  bool uses_onednn() const noexcept { return onednn_; }

 private:
  struct Conv {
    torch::Tensor weight, bias;  // folded; weight oneDNN-prepacked when onednn_
    std::int64_t stride = 1, padding = 0;
  };
  struct Block {
    Conv conv1, conv2;
    std::optional<Conv> downsample;
  };
  struct Attention {
    torch::Tensor w_qk, b_qk, w_q, b_q, w_k, b_k, w_v, b_v, w_out, b_out;
    std::int64_t heads = 1;
  };
  struct Ffn {
    torch::Tensor w1, b1, w2, b2, norm_w, norm_b;
  };
  struct EncoderLayer {
    Attention attn;
    torch::Tensor norm1_w, norm1_b;
    Ffn ffn;
  };
  struct DecoderLayer {
    Attention self_attn, cross_attn;
    torch::Tensor norm1_w, norm1_b, norm2_w, norm2_b;
    Ffn ffn;
  };

  Conv fold(torch::nn::Conv2d& conv, torch::nn::BatchNorm2d& bn) const;
  torch::Tensor conv(const Conv& c, const torch::Tensor& x) const;
  torch::Tensor backbone(const torch::Tensor& images) const;
  torch::Tensor attend(const Attention& a, const torch::Tensor& q_projected, const torch::Tensor& k,
                       const torch::Tensor& v) const;
  torch::Tensor norm(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b) const;
  torch::Tensor ffn_block(const Ffn& f, const torch::Tensor& x) const;
  void prepare_positions(std::int64_t h, std::int64_t w);

  ActConfig config_;
  bool onednn_ = false;
  bool pre_norm_ = false;
  bool gelu_ = false;
  Conv stem_;
  std::vector<Block> blocks_;
  torch::Tensor proj_w_, proj_b_;  // encoder_img_feat_input_proj as a matrix (D, C)
  torch::Tensor state_w_, state_b_;
  torch::Tensor latent_token_;  // (1, D): the latent projection of z = 0
  torch::Tensor pos_1d_;        // (2, D)
  std::vector<EncoderLayer> encoder_;
  std::optional<torch::Tensor> encoder_final_norm_w_, encoder_final_norm_b_;
  std::vector<DecoderLayer> decoder_;
  torch::Tensor decoder_norm_w_, decoder_norm_b_;
  torch::Tensor query_pos_;      // (chunk, D)
  torch::Tensor first_x_;        // the first decoder layer after its self-attention (chunk, D)
  torch::Tensor first_cross_q_;  // its cross-attention queries, projected (chunk, D)
  torch::Tensor head_w_, head_b_;
  torch::Tensor pixel_scale_, pixel_shift_;  // (K, 3, 1, 1)
  // Built at the first forward, when the feature map's size is known.
  torch::Tensor input_;    // (K, 3, H, W) float, reused
  torch::Tensor enc_pos_;  // (2 + K h w, D)
  std::int64_t feat_h_ = -1, feat_w_ = -1;
  std::mutex mutex_;
};

}  // namespace avaloha::act::detail
