// ACT's inference plan: the same arithmetic as ActModelImpl::forward in eval mode (LeRobot's
// modeling_act.py), with the work that does not depend on the observation done once at build.
#include "inference_plan.hpp"

#include <ATen/Context.h>
#include <ATen/ops/mkldnn_convolution.h>
#include <ATen/ops/mkldnn_max_pool2d.h>
#include <ATen/ops/mkldnn_reorder_conv2d_weight.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace avaloha::act::detail {

namespace {
torch::Tensor clone_of(const torch::Tensor& t) {
  return t.detach().to(torch::kCPU).to(torch::kFloat32).contiguous().clone();
}
}  // namespace

InferencePlan::Conv InferencePlan::fold(torch::nn::Conv2d& conv, torch::nn::BatchNorm2d& bn) const {
  // Eval-mode batch norm (= FrozenBatchNorm2d) after a bias-free convolution is one convolution:
  // w' = w * g / sqrt(var + eps), b' = beta - mean * g / sqrt(var + eps).
  const double eps = bn->options.eps();
  auto scale = clone_of(bn->weight) / torch::sqrt(clone_of(bn->running_var) + eps);
  Conv c;
  c.weight = (clone_of(conv->weight) * scale.view({-1, 1, 1, 1})).contiguous();
  c.bias = (clone_of(bn->bias) - clone_of(bn->running_mean) * scale).contiguous();
  c.stride = conv->options.stride()->at(0);
  c.padding = conv->options.kernel_size()->at(0) / 2;  // ResNet-18 pads every convolution so
  // (7x7: 3, 3x3: 1, 1x1: 0)
  if (onednn_)
    c.weight = at::mkldnn_reorder_conv2d_weight(c.weight.to_mkldnn(), {c.padding, c.padding},
                                                {c.stride, c.stride}, {1, 1}, 1);
  return c;
}

InferencePlan::InferencePlan(ActModelImpl& m, const std::vector<std::array<float, 3>>& image_mean,
                             const std::vector<std::array<float, 3>>& image_std, double eps)
    : config_(m.config),
      onednn_(at::hasMKLDNN()),
      pre_norm_(m.config.pre_norm),
      gelu_(m.config.feedforward_activation == "gelu") {
  torch::NoGradGuard no_grad;
  const auto& c = config_;
  const auto d = static_cast<std::int64_t>(c.dim_model);
  auto& bb = *m.backbone;
  stem_ = fold(bb.conv1, bb.bn1);
  for (auto* layer : {&bb.layer1, &bb.layer2, &bb.layer3, &bb.layer4})
    for (const auto& child : (*layer)->children()) {
      auto* b = child->as<BasicBlockImpl>();
      Block blk;
      blk.conv1 = fold(b->conv1, b->bn1);
      blk.conv2 = fold(b->conv2, b->bn2);
      if (b->downsample) {
        auto ds_conv = torch::nn::Conv2d(
            std::dynamic_pointer_cast<torch::nn::Conv2dImpl>(b->downsample->ptr(0)));
        auto ds_bn = torch::nn::BatchNorm2d(
            std::dynamic_pointer_cast<torch::nn::BatchNorm2dImpl>(b->downsample->ptr(1)));
        blk.downsample = fold(ds_conv, ds_bn);
      }
      blocks_.push_back(std::move(blk));
    }
  proj_w_ = clone_of(m.encoder_img_feat_input_proj->weight).view({d, -1});
  proj_b_ = clone_of(m.encoder_img_feat_input_proj->bias);
  state_w_ = clone_of(m.encoder_robot_state_input_proj->weight);
  state_b_ = clone_of(m.encoder_robot_state_input_proj->bias);
  // z = 0 at inference (LeRobot: the VAE runs only in training), so its token is the bias.
  latent_token_ = clone_of(m.encoder_latent_input_proj->bias).view({1, d});
  pos_1d_ = clone_of(m.encoder_1d_feature_pos_embed->weight);
  auto attention = [&](torch::nn::MultiheadAttention& a) {
    Attention out;
    out.heads = a->options.num_heads();
    const auto w = clone_of(a->in_proj_weight), b = clone_of(a->in_proj_bias);
    out.w_qk = w.narrow(0, 0, 2 * d).contiguous();
    out.b_qk = b.narrow(0, 0, 2 * d).contiguous();
    out.w_q = w.narrow(0, 0, d).contiguous();
    out.b_q = b.narrow(0, 0, d).contiguous();
    out.w_k = w.narrow(0, d, d).contiguous();
    out.b_k = b.narrow(0, d, d).contiguous();
    out.w_v = w.narrow(0, 2 * d, d).contiguous();
    out.b_v = b.narrow(0, 2 * d, d).contiguous();
    out.w_out = clone_of(a->out_proj->weight);
    out.b_out = clone_of(a->out_proj->bias);
    return out;
  };
  auto ffn = [&](torch::nn::Linear& l1, torch::nn::Linear& l2, torch::nn::LayerNorm& n) {
    return Ffn{clone_of(l1->weight), clone_of(l1->bias),  clone_of(l2->weight),
               clone_of(l2->bias),   clone_of(n->weight), clone_of(n->bias)};
  };
  for (const auto& l : *m.encoder->layers) {
    auto* e = l->as<EncoderLayerImpl>();
    encoder_.push_back({attention(e->self_attn), clone_of(e->norm1->weight),
                        clone_of(e->norm1->bias), ffn(e->linear1, e->linear2, e->norm2)});
  }
  if (m.encoder->norm) {
    encoder_final_norm_w_ = clone_of(m.encoder->norm->weight);
    encoder_final_norm_b_ = clone_of(m.encoder->norm->bias);
  }
  for (const auto& l : *m.decoder->layers) {
    auto* e = l->as<DecoderLayerImpl>();
    decoder_.push_back({attention(e->self_attn), attention(e->multihead_attn),
                        clone_of(e->norm1->weight), clone_of(e->norm1->bias),
                        clone_of(e->norm2->weight), clone_of(e->norm2->bias),
                        ffn(e->linear1, e->linear2, e->norm3)});
  }
  decoder_norm_w_ = clone_of(m.decoder->norm->weight);
  decoder_norm_b_ = clone_of(m.decoder->norm->bias);
  head_w_ = clone_of(m.action_head->weight);
  head_b_ = clone_of(m.action_head->bias);
  query_pos_ = clone_of(m.decoder_pos_embed->weight);
  // The decoder's input is zeros: its first self-attention block and the queries of its first
  // cross-attention do not depend on the observation.
  {
    const auto& l = decoder_.front();
    const auto zeros = torch::zeros({c.chunk_size, d});
    const double scaling = 1.0 / std::sqrt(static_cast<double>(d / l.self_attn.heads));
    auto y = pre_norm_ ? norm(zeros, l.norm1_w, l.norm1_b) : zeros;
    auto qk = torch::linear(y + query_pos_, l.self_attn.w_qk, l.self_attn.b_qk);
    auto sa = attend(l.self_attn, qk.narrow(1, 0, d) * scaling, qk.narrow(1, d, d),
                     torch::linear(y, l.self_attn.w_v, l.self_attn.b_v));
    first_x_ = pre_norm_ ? (zeros + sa) : norm(zeros + sa, l.norm1_w, l.norm1_b);
    auto q_in = (pre_norm_ ? norm(first_x_, l.norm2_w, l.norm2_b) : first_x_) + query_pos_;
    const double cross_scaling = 1.0 / std::sqrt(static_cast<double>(d / l.cross_attn.heads));
    first_cross_q_ =
        (torch::linear(q_in, l.cross_attn.w_q, l.cross_attn.b_q) * cross_scaling).contiguous();
  }
  const auto k = static_cast<std::int64_t>(c.cameras.size());
  pixel_scale_ = torch::empty({k, 3, 1, 1});
  pixel_shift_ = torch::empty({k, 3, 1, 1});
  for (std::int64_t i = 0; i < k; ++i)
    for (int ch = 0; ch < 3; ++ch) {
      const double sd = image_std[i][ch] + eps;
      pixel_scale_[i][ch][0][0] = 1.0 / (255.0 * sd);
      pixel_shift_[i][ch][0][0] = -image_mean[i][ch] / sd;
    }
  input_ = torch::empty({k, 3, c.image_height, c.image_width});
}

torch::Tensor InferencePlan::conv(const Conv& c, const torch::Tensor& x) const {
  if (onednn_)
    return at::mkldnn_convolution(x, c.weight, c.bias, {c.padding, c.padding}, {c.stride, c.stride},
                                  {1, 1}, 1);
  return torch::conv2d(x, c.weight, c.bias, c.stride, c.padding);
}

torch::Tensor InferencePlan::backbone(const torch::Tensor& images) const {
  auto x = onednn_ ? images.to_mkldnn() : images;
  x = conv(stem_, x).relu_();
  x = onednn_ ? at::mkldnn_max_pool2d(x, {3, 3}, {2, 2}, {1, 1}) : torch::max_pool2d(x, 3, 2, 1);
  for (const auto& b : blocks_) {  // in place where the result is new: no extra maps
    auto identity = b.downsample ? conv(*b.downsample, x) : x;
    auto y = conv(b.conv1, x).relu_();
    x = conv(b.conv2, y).add_(identity).relu_();
  }
  return onednn_ ? x.to_dense() : x;
}

torch::Tensor InferencePlan::attend(const Attention& a, const torch::Tensor& q,
                                    const torch::Tensor& k, const torch::Tensor& v) const {
  const auto nq = q.size(0), nk = k.size(0), d = q.size(1), dh = d / a.heads;
  auto qh = q.reshape({nq, a.heads, dh}).transpose(0, 1);                  // (H, Nq, dh)
  auto kt = k.reshape({nk, a.heads, dh}).permute({1, 2, 0}).contiguous();  // (H, dh, Nk)
  auto vh = v.reshape({nk, a.heads, dh}).transpose(0, 1).contiguous();     // (H, Nk, dh)
  // Queries a block at a time, so the scores (H x block x Nk) stay in cache at thousands of
  // tokens (6 cameras at 480x640: 1802); the softmax in place, max subtracted as torch's does.
  constexpr std::int64_t kBlock = 256;
  auto o = torch::empty({nq, a.heads, dh});  // token-major: (Nq, D) without another copy
  for (std::int64_t s0 = 0; s0 < nq; s0 += kBlock) {
    const auto b = std::min(kBlock, nq - s0);
    auto scores = torch::bmm(qh.narrow(1, s0, b), kt);  // (H, b, Nk)
    scores.sub_(scores.amax(-1, true)).exp_();
    scores.div_(scores.sum(-1, true));
    o.narrow(0, s0, b).copy_(torch::bmm(scores, vh).transpose(0, 1));
  }
  return torch::linear(o.view({nq, d}), a.w_out, a.b_out);
}

torch::Tensor InferencePlan::norm(const torch::Tensor& x, const torch::Tensor& w,
                                  const torch::Tensor& b) const {
  return torch::layer_norm(x, {x.size(-1)}, w, b, 1e-5);
}

torch::Tensor InferencePlan::ffn_block(const Ffn& f, const torch::Tensor& x) const {
  auto inner = [&](const torch::Tensor& y) {
    auto h = torch::linear(y, f.w1, f.b1);
    h = gelu_ ? torch::gelu(h) : torch::relu(h);
    return torch::linear(h, f.w2, f.b2);
  };
  if (pre_norm_) return x + inner(norm(x, f.norm_w, f.norm_b));
  return norm(x + inner(x), f.norm_w, f.norm_b);
}

void InferencePlan::prepare_positions(std::int64_t h, std::int64_t w) {
  const auto k = static_cast<std::int64_t>(config_.cameras.size());
  const auto d = static_cast<std::int64_t>(config_.dim_model);
  auto p = sinusoid_2d(config_.dim_model, static_cast<int>(h), static_cast<int>(w))[0]
               .reshape({d, h * w})
               .t();  // (hw, D)
  enc_pos_ = torch::cat({pos_1d_, p.repeat({k, 1})}, 0).contiguous();
  feat_h_ = h;
  feat_w_ = w;
}

torch::Tensor InferencePlan::forward(std::span<const float> state,
                                     std::span<const hal::FrameView> frames) {
  std::lock_guard lock(mutex_);
  torch::InferenceMode inference;
  const auto d = static_cast<std::int64_t>(config_.dim_model);
  const auto k = static_cast<std::int64_t>(frames.size());
  // uint8 HWC -> normalised float CHW, straight into the reused input batch.
  for (std::int64_t i = 0; i < k; ++i) {
    const auto& f = frames[static_cast<std::size_t>(i)];
    input_[i].copy_(
        torch::from_blob(const_cast<std::uint8_t*>(f.rgb), {f.height, f.width, 3}, torch::kUInt8)
            .permute({2, 0, 1}));
  }
  input_.mul_(pixel_scale_).add_(pixel_shift_);
  auto feat = backbone(input_);  // (K, C, h, w)
  if (feat.size(2) != feat_h_ || feat.size(3) != feat_w_)
    prepare_positions(feat.size(2), feat.size(3));
  const auto hw = feat.size(2) * feat.size(3);
  auto img_tokens =
      torch::linear(feat.flatten(2).permute({0, 2, 1}).reshape({k * hw, feat.size(1)}), proj_w_,
                    proj_b_);  // (K hw, D), cameras one after the other, each row-major
  auto st = torch::from_blob(const_cast<float*>(state.data()),
                             {1, static_cast<std::int64_t>(state.size())}, torch::kFloat32);
  auto x = torch::cat({latent_token_, torch::linear(st, state_w_, state_b_), img_tokens}, 0);
  const auto& pos = enc_pos_;
  for (const auto& l : encoder_) {
    const double scaling = 1.0 / std::sqrt(static_cast<double>(d / l.attn.heads));
    auto y = pre_norm_ ? norm(x, l.norm1_w, l.norm1_b) : x;
    auto qk = torch::linear(y + pos, l.attn.w_qk, l.attn.b_qk);
    auto a = attend(l.attn, qk.narrow(1, 0, d) * scaling, qk.narrow(1, d, d),
                    torch::linear(y, l.attn.w_v, l.attn.b_v));
    x = pre_norm_ ? x + a : norm(x + a, l.norm1_w, l.norm1_b);
    x = ffn_block(l.ffn, x);
  }
  if (encoder_final_norm_w_) x = norm(x, *encoder_final_norm_w_, *encoder_final_norm_b_);
  const auto memory = x;
  const auto memory_keys = memory + pos;
  torch::Tensor q;
  for (std::size_t i = 0; i < decoder_.size(); ++i) {
    const auto& l = decoder_[i];
    const double scaling = 1.0 / std::sqrt(static_cast<double>(d / l.cross_attn.heads));
    torch::Tensor cross_q;
    if (i == 0) {
      q = first_x_;
      cross_q = first_cross_q_;
    } else {
      auto y = pre_norm_ ? norm(q, l.norm1_w, l.norm1_b) : q;
      auto qk = torch::linear(y + query_pos_, l.self_attn.w_qk, l.self_attn.b_qk);
      auto sa = attend(l.self_attn, qk.narrow(1, 0, d) * scaling, qk.narrow(1, d, d),
                       torch::linear(y, l.self_attn.w_v, l.self_attn.b_v));
      q = pre_norm_ ? q + sa : norm(q + sa, l.norm1_w, l.norm1_b);
      cross_q = torch::linear((pre_norm_ ? norm(q, l.norm2_w, l.norm2_b) : q) + query_pos_,
                              l.cross_attn.w_q, l.cross_attn.b_q) *
                scaling;
    }
    auto ca = attend(l.cross_attn, cross_q,
                     torch::linear(memory_keys, l.cross_attn.w_k, l.cross_attn.b_k),
                     torch::linear(memory, l.cross_attn.w_v, l.cross_attn.b_v));
    q = pre_norm_ ? q + ca : norm(q + ca, l.norm2_w, l.norm2_b);
    q = ffn_block(l.ffn, q);
  }
  q = norm(q, decoder_norm_w_, decoder_norm_b_);
  return torch::linear(q, head_w_, head_b_).contiguous();  // (chunk, A)
}

}  // namespace avaloha::act::detail
