// ACT's forward pass, step by step as LeRobot's modeling_act.py does it
// (act_lerobot_facts 1.3-1.6).
#include "modules.hpp"

#include <cmath>

namespace avaloha::act::detail {

namespace nn = torch::nn;

namespace {
nn::Conv2d conv(int in, int out, int k, int stride, int pad) {
  return nn::Conv2d(nn::Conv2dOptions(in, out, k).stride(stride).padding(pad).bias(false));
}

torch::Tensor activate(const std::string& name, const torch::Tensor& x) {
  if (name == "gelu") return torch::gelu(x);
  if (name == "glu") return torch::glu(x, -1);
  return torch::relu(x);
}

// One sub-layer with its residual: post-norm norm(x + drop(f(x))) as LeRobot's default, or
// pre-norm x + drop(f(norm(x))).
template <class F>
torch::Tensor residual(bool pre_norm, const torch::Tensor& x, nn::LayerNorm& norm,
                       nn::Dropout& drop, F&& f) {
  if (pre_norm) return x + drop->forward(f(norm->forward(x)));
  return norm->forward(x + drop->forward(f(x)));
}

nn::MultiheadAttention attention(const ActConfig& c) {
  return nn::MultiheadAttention(
      nn::MultiheadAttentionOptions(c.dim_model, c.n_heads).dropout(c.dropout));
}
}  // namespace

// ---- backbone ----------------------------------------------------------------------------------

BasicBlockImpl::BasicBlockImpl(int in, int out, int stride, bool frozen) {
  conv1 = register_module("conv1", conv(in, out, 3, stride, 1));
  bn1 = register_module("bn1", nn::BatchNorm2d(out));
  conv2 = register_module("conv2", conv(out, out, 3, 1, 1));
  bn2 = register_module("bn2", nn::BatchNorm2d(out));
  if (stride != 1 || in != out) {
    downsample = register_module("downsample",
                                 nn::Sequential(conv(in, out, 1, stride, 0), nn::BatchNorm2d(out)));
  }
  (void)frozen;
}

torch::Tensor BasicBlockImpl::forward(torch::Tensor x) {
  auto identity = downsample ? downsample->forward(x) : x;
  auto y = torch::relu(bn1->forward(conv1->forward(x)));
  y = bn2->forward(conv2->forward(y));
  return torch::relu(y + identity);
}

ResNet18Impl::ResNet18Impl(int width, bool frozen_norm) : width_(width), frozen_(frozen_norm) {
  conv1 = register_module("conv1", conv(3, width, 7, 2, 3));
  bn1 = register_module("bn1", nn::BatchNorm2d(width));
  auto stage = [&](int in, int out, int stride) {
    return nn::Sequential(BasicBlock(in, out, stride, frozen_norm),
                          BasicBlock(out, out, 1, frozen_norm));
  };
  layer1 = register_module("layer1", stage(width, width, 1));
  layer2 = register_module("layer2", stage(width, 2 * width, 2));
  layer3 = register_module("layer3", stage(2 * width, 4 * width, 2));
  layer4 = register_module("layer4", stage(4 * width, 8 * width, 2));
  // torchvision's init: Kaiming (fan_out, relu) for convs, BN weight 1 / bias 0.
  for (auto& m : modules(/*include_self=*/false)) {
    if (auto* c = m->as<nn::Conv2d>()) {
      nn::init::kaiming_normal_(c->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* b = m->as<nn::BatchNorm2d>()) {
      if (frozen_norm) {  // FrozenBatchNorm2d: all four tensors are buffers
        b->weight.set_requires_grad(false);
        b->bias.set_requires_grad(false);
      }
    }
  }
  train(true);
}

void ResNet18Impl::train(bool on) {
  nn::Module::train(on);
  if (!frozen_) return;
  for (auto& m : modules(/*include_self=*/false))
    if (m->as<nn::BatchNorm2d>()) m->eval();  // FrozenBatchNorm2d never updates its statistics
}

torch::Tensor ResNet18Impl::forward(torch::Tensor x) {
  x = torch::relu(bn1->forward(conv1->forward(x)));
  x = torch::max_pool2d(x, 3, 2, 1);
  return layer4->forward(layer3->forward(layer2->forward(layer1->forward(x))));
}

// ---- transformer
// ---------------------------------------------------------------------------------

EncoderLayerImpl::EncoderLayerImpl(const ActConfig& c)
    : pre_norm(c.pre_norm), activation(c.feedforward_activation) {
  self_attn = register_module("self_attn", attention(c));
  linear1 = register_module("linear1", nn::Linear(c.dim_model, c.dim_feedforward));
  dropout = register_module("dropout", nn::Dropout(c.dropout));
  linear2 = register_module("linear2", nn::Linear(c.dim_feedforward, c.dim_model));
  norm1 = register_module("norm1", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
  norm2 = register_module("norm2", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
  dropout1 = register_module("dropout1", nn::Dropout(c.dropout));
  dropout2 = register_module("dropout2", nn::Dropout(c.dropout));
}

torch::Tensor EncoderLayerImpl::forward(torch::Tensor x, const torch::Tensor& pos,
                                        const torch::Tensor& pad_mask) {
  x = residual(pre_norm, x, norm1, dropout1, [&](const torch::Tensor& y) {
    const auto qk = y + pos;  // positions go into queries and keys, never the values
    return std::get<0>(self_attn->forward(qk, qk, y, pad_mask, /*need_weights=*/false));
  });
  return residual(pre_norm, x, norm2, dropout2, [&](const torch::Tensor& y) {
    return linear2->forward(dropout->forward(activate(activation, linear1->forward(y))));
  });
}

EncoderImpl::EncoderImpl(const ActConfig& c, int n) {
  layers = register_module("layers", nn::ModuleList());
  for (int i = 0; i < n; ++i)
    layers->push_back(EncoderLayer(c));
  if (c.pre_norm)
    norm = register_module("norm", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
}

torch::Tensor EncoderImpl::forward(torch::Tensor x, const torch::Tensor& pos,
                                   const torch::Tensor& pad_mask) {
  for (const auto& l : *layers)
    x = l->as<EncoderLayer>()->forward(x, pos, pad_mask);
  return norm ? norm->forward(x) : x;
}

DecoderLayerImpl::DecoderLayerImpl(const ActConfig& c)
    : pre_norm(c.pre_norm), activation(c.feedforward_activation) {
  self_attn = register_module("self_attn", attention(c));
  multihead_attn = register_module("multihead_attn", attention(c));
  linear1 = register_module("linear1", nn::Linear(c.dim_model, c.dim_feedforward));
  dropout = register_module("dropout", nn::Dropout(c.dropout));
  linear2 = register_module("linear2", nn::Linear(c.dim_feedforward, c.dim_model));
  norm1 = register_module("norm1", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
  norm2 = register_module("norm2", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
  norm3 = register_module("norm3", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
  dropout1 = register_module("dropout1", nn::Dropout(c.dropout));
  dropout2 = register_module("dropout2", nn::Dropout(c.dropout));
  dropout3 = register_module("dropout3", nn::Dropout(c.dropout));
}

torch::Tensor DecoderLayerImpl::forward(torch::Tensor x, const torch::Tensor& memory,
                                        const torch::Tensor& mem_pos,
                                        const torch::Tensor& query_pos) {
  x = residual(pre_norm, x, norm1, dropout1, [&](const torch::Tensor& y) {
    const auto qk = y + query_pos;
    return std::get<0>(self_attn->forward(qk, qk, y, {}, false));
  });
  x = residual(pre_norm, x, norm2, dropout2, [&](const torch::Tensor& y) {
    return std::get<0>(multihead_attn->forward(y + query_pos, memory + mem_pos, memory, {}, false));
  });
  return residual(pre_norm, x, norm3, dropout3, [&](const torch::Tensor& y) {
    return linear2->forward(dropout->forward(activate(activation, linear1->forward(y))));
  });
}

DecoderImpl::DecoderImpl(const ActConfig& c) {
  layers = register_module("layers", nn::ModuleList());
  for (int i = 0; i < c.n_decoder_layers; ++i)
    layers->push_back(DecoderLayer(c));
  norm = register_module("norm", nn::LayerNorm(nn::LayerNormOptions({c.dim_model})));
}

torch::Tensor DecoderImpl::forward(torch::Tensor x, const torch::Tensor& memory,
                                   const torch::Tensor& mem_pos, const torch::Tensor& query_pos) {
  for (const auto& l : *layers)
    x = l->as<DecoderLayer>()->forward(x, memory, mem_pos, query_pos);
  return norm->forward(x);
}

// ---- embeddings --------------------------------------------------------------------------------

torch::Tensor sinusoid_1d(int positions, int dim) {
  auto table = torch::empty({positions, dim}, torch::kFloat64);
  auto a = table.accessor<double, 2>();
  for (int p = 0; p < positions; ++p)
    for (int j = 0; j < dim; ++j) {
      const double angle = p / std::pow(10000.0, 2.0 * (j / 2) / dim);
      a[p][j] = j % 2 == 0 ? std::sin(angle) : std::cos(angle);
    }
  return table.to(torch::kFloat32);
}

torch::Tensor sinusoid_2d(int dim, int h, int w) {
  const int half = dim / 2;
  constexpr double kTwoPi = 2.0 * M_PI;
  const auto opts = torch::TensorOptions().dtype(torch::kFloat32);
  auto y = torch::arange(1, h + 1, opts) / (h + 1e-6f) * kTwoPi;  // indices start at 1
  auto x = torch::arange(1, w + 1, opts) / (w + 1e-6f) * kTwoPi;
  auto c = torch::arange(half, opts);
  auto inv_freq = torch::pow(10000.0f, 2.0f * torch::floor(c / 2.0f) / half);
  auto ey = y.unsqueeze(1) / inv_freq;             // (h, half)
  auto ex = x.unsqueeze(1) / inv_freq;             // (w, half)
  auto interleave = [&](const torch::Tensor& v) {  // even channels sin, odd cos
    auto out = v.clone();
    out.index_put_(
        {torch::indexing::Slice(), torch::indexing::Slice(0, torch::indexing::None, 2)},
        v.index({torch::indexing::Slice(), torch::indexing::Slice(0, torch::indexing::None, 2)})
            .sin());
    out.index_put_(
        {torch::indexing::Slice(), torch::indexing::Slice(1, torch::indexing::None, 2)},
        v.index({torch::indexing::Slice(), torch::indexing::Slice(1, torch::indexing::None, 2)})
            .cos());
    return out;
  };
  auto py = interleave(ey).unsqueeze(1).expand({h, w, half});
  auto px = interleave(ex).unsqueeze(0).expand({h, w, half});
  return torch::cat({py, px}, 2).permute({2, 0, 1}).unsqueeze(0).contiguous();
}

// ---- ACT ---------------------------------------------------------------------------------------

ActModelImpl::ActModelImpl(const ActConfig& c) : config(c) {
  const int d = c.dim_model;
  backbone = register_module("backbone", ResNet18(c.backbone_width, c.frozen_backbone_norm));
  if (c.use_vae) {
    vae_encoder = register_module("vae_encoder", Encoder(c, c.n_vae_encoder_layers));
    vae_encoder_cls_embed = register_module("vae_encoder_cls_embed", nn::Embedding(1, d));
    vae_encoder_robot_state_input_proj =
        register_module("vae_encoder_robot_state_input_proj", nn::Linear(c.state_dim, d));
    vae_encoder_action_input_proj =
        register_module("vae_encoder_action_input_proj", nn::Linear(c.action_dim, d));
    vae_encoder_latent_output_proj =
        register_module("vae_encoder_latent_output_proj", nn::Linear(d, 2 * c.latent_dim));
    vae_encoder_pos_enc =
        register_buffer("vae_encoder_pos_enc", sinusoid_1d(c.chunk_size + 2, d).unsqueeze(0));
  }
  encoder = register_module("encoder", Encoder(c, c.n_encoder_layers));
  decoder = register_module("decoder", Decoder(c));
  encoder_robot_state_input_proj =
      register_module("encoder_robot_state_input_proj", nn::Linear(c.state_dim, d));
  encoder_latent_input_proj =
      register_module("encoder_latent_input_proj", nn::Linear(c.latent_dim, d));
  encoder_img_feat_input_proj =
      register_module("encoder_img_feat_input_proj",
                      nn::Conv2d(nn::Conv2dOptions(backbone->out_channels(), d, 1).bias(true)));
  encoder_1d_feature_pos_embed =
      register_module("encoder_1d_feature_pos_embed", nn::Embedding(2, d));
  decoder_pos_embed = register_module("decoder_pos_embed", nn::Embedding(c.chunk_size, d));
  action_head = register_module("action_head", nn::Linear(d, c.action_dim));
  // Xavier-uniform on the transformer's matrices only, as LeRobot's _reset_parameters.
  for (nn::Module* part : {static_cast<nn::Module*>(encoder.ptr().get()),
                           static_cast<nn::Module*>(decoder.ptr().get())})
    for (auto& p : part->parameters())
      if (p.dim() > 1) nn::init::xavier_uniform_(p);
}

ActOutput ActModelImpl::forward(const torch::Tensor& state,
                                const std::vector<torch::Tensor>& images,
                                const torch::Tensor& actions, const torch::Tensor& is_pad,
                                const torch::Tensor& noise) {
  const auto batch = state.size(0);
  const int d = config.dim_model;
  ActOutput out;
  torch::Tensor z;
  if (config.use_vae && is_training() && actions.defined()) {
    auto cls = vae_encoder_cls_embed->weight.unsqueeze(0).expand({batch, 1, d});
    auto st = vae_encoder_robot_state_input_proj->forward(state).unsqueeze(1);
    auto ac = vae_encoder_action_input_proj->forward(actions);
    auto tokens = torch::cat({cls, st, ac}, 1).permute({1, 0, 2});  // (S+2, B, D)
    auto pos = vae_encoder_pos_enc.detach().permute({1, 0, 2});     // (S+2, 1, D)
    auto mask =
        torch::cat({torch::zeros({batch, 2},
                                 torch::TensorOptions().dtype(torch::kBool).device(state.device())),
                    is_pad.to(torch::kBool)},
                   1);
    auto cls_out = vae_encoder->forward(tokens, pos, mask).select(0, 0);  // (B, D)
    auto pdf = vae_encoder_latent_output_proj->forward(cls_out);
    out.mu = pdf.narrow(1, 0, config.latent_dim);
    out.log_sigma_x2 = pdf.narrow(1, config.latent_dim, config.latent_dim);
    z = out.mu + torch::exp(out.log_sigma_x2 / 2) *
                     (noise.defined() ? noise.to(out.mu.device()) : torch::randn_like(out.mu));
  } else {
    z = torch::zeros({batch, config.latent_dim}, state.options());
  }
  std::vector<torch::Tensor> tokens = {encoder_latent_input_proj->forward(z).unsqueeze(0),
                                       encoder_robot_state_input_proj->forward(state).unsqueeze(0)};
  std::vector<torch::Tensor> pos = {
      encoder_1d_feature_pos_embed->weight.narrow(0, 0, 1).unsqueeze(1),
      encoder_1d_feature_pos_embed->weight.narrow(0, 1, 1).unsqueeze(1)};
  for (const auto& img : images) {
    auto feat = backbone->forward(img);
    const auto h = static_cast<int>(feat.size(2)), w = static_cast<int>(feat.size(3));
    auto p = sinusoid_2d(d, h, w).to(feat.device());
    feat = encoder_img_feat_input_proj->forward(feat);
    tokens.push_back(feat.flatten(2).permute({2, 0, 1}));  // (h w, B, D), row-major
    pos.push_back(p.flatten(2).permute({2, 0, 1}));        // (h w, 1, D)
  }
  auto enc_in = torch::cat(tokens, 0);
  auto enc_pos = torch::cat(pos, 0);
  auto memory = encoder->forward(enc_in, enc_pos, {});
  auto dec_in = torch::zeros({config.chunk_size, batch, d}, memory.options());
  auto dec = decoder->forward(dec_in, memory, enc_pos, decoder_pos_embed->weight.unsqueeze(1));
  out.actions = action_head->forward(dec.transpose(0, 1));
  return out;
}

std::vector<std::pair<std::string, torch::Tensor>> ActModelImpl::state_tensors() {
  std::vector<std::pair<std::string, torch::Tensor>> v;
  for (const auto& p : named_parameters(/*recurse=*/true))
    if (p.value().defined()) v.emplace_back(p.key(), p.value());
  for (const auto& b : named_buffers(/*recurse=*/true)) {
    if (!b.value().defined()) continue;
    const auto& k = b.key();
    if (k.size() >= 19 && k.compare(k.size() - 19, 19, "num_batches_tracked") == 0) continue;
    v.emplace_back(k, b.value());
  }
  return v;
}

Loss act_loss(const ActOutput& out, const torch::Tensor& target, const torch::Tensor& is_pad,
              double kl_weight, const torch::Tensor& weight) {
  Loss l;
  auto valid = (~is_pad.to(torch::kBool)).unsqueeze(-1).to(out.actions.dtype());  // (B,S,1)
  if (weight.defined()) valid = valid * weight.unsqueeze(-1).to(valid.dtype());
  auto err = torch::abs(out.actions - target) * valid;
  const auto n = torch::clamp_min(valid.sum() * out.actions.size(2), 1.0);
  l.l1 = err.sum() / n;
  if (out.mu.defined()) {
    l.kl = (-0.5 * (1 + out.log_sigma_x2 - out.mu.pow(2) - out.log_sigma_x2.exp())).sum(-1).mean();
    l.total = l.l1 + kl_weight * l.kl;
  } else {
    l.kl = torch::zeros({}, l.l1.options());
    l.total = l.l1;
  }
  return l;
}

}  // namespace avaloha::act::detail
