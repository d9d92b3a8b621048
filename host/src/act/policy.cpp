// The ACT policy: configuration, statistics, LeRobot's checkpoint layout (config.json,
// model.safetensors, processor safetensors), and chunk prediction from HAL frames.
#include "host/act/policy.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>

#include "hal/json_file.hpp"
#include "host/act/safetensors.hpp"
#include "modules.hpp"
#include "policy_impl.hpp"

namespace avaloha::act {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {
const char* kNormalizerFile = "policy_preprocessor_step_3_normalizer_processor.safetensors";
const char* kUnnormalizerFile = "policy_postprocessor_step_0_unnormalizer_processor.safetensors";

std::string image_key(const std::string& cam) {
  return "observation.images." + cam;
}

// A file's tensor as a float32 torch tensor of its shape.
torch::Tensor tensor_of(const SafetensorsFile& f, const TensorInfo& t) {
  return torch::tensor(f.floats(t)).view(t.shape);
}

std::string shape_text(const std::vector<std::int64_t>& s) {
  std::string t = "[";
  for (std::size_t i = 0; i < s.size(); ++i)
    t += (i ? ", " : "") + std::to_string(s[i]);
  return t + "]";
}
}  // namespace

// ---- Impl --------------------------------------------------------------------------------------

ActPolicy::ActPolicy(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ActPolicy::ActPolicy(ActPolicy&&) noexcept = default;
ActPolicy& ActPolicy::operator=(ActPolicy&&) noexcept = default;
ActPolicy::~ActPolicy() = default;

const ActConfig& ActPolicy::config() const noexcept {
  return impl_->config;
}
const NormStats& ActPolicy::stats() const noexcept {
  return impl_->stats;
}

void ActPolicy::set_execution(int n_action_steps, std::optional<double> coeff) {
  auto c = impl_->config;
  c.n_action_steps = n_action_steps;
  c.temporal_ensemble_coeff = coeff;
  c.validate();
  impl_->config = c;
}

void ActPolicy::set_threads(int n) {
  torch::set_num_threads(std::max(1, n));
}

std::int64_t ActPolicy::parameter_count() const {
  std::int64_t n = 0;
  for (const auto& p : impl_->model->parameters())  // frozen batch norm is buffers in LeRobot
    if (p.defined() && p.requires_grad()) n += p.numel();
  return n;
}

void check_stats(const ActConfig& c, const NormStats& s, const std::string& where) {
  auto need = [&](const std::vector<float>& v, int n, const char* what) {
    if (static_cast<int>(v.size()) != n)
      throw std::runtime_error(where + ": " + what + " has " + std::to_string(v.size()) +
                               " values, the model needs " + std::to_string(n));
    for (float x : v)
      if (!std::isfinite(x))
        throw std::runtime_error(where + ": " + what + " is not finite (uninitialised stats?)");
  };
  need(s.state_mean, c.state_dim, "observation.state.mean");
  need(s.state_std, c.state_dim, "observation.state.std");
  need(s.action_mean, c.action_dim, "action.mean");
  need(s.action_std, c.action_dim, "action.std");
  for (const auto& cam : c.cameras)
    if (!s.image_mean.count(cam) || !s.image_std.count(cam))
      throw std::runtime_error(where + ": no statistics for camera " + image_key(cam));
}

std::unique_ptr<ActPolicy::Impl> make_impl(const ActConfig& c, const NormStats& s) {
  auto impl = std::make_unique<ActPolicy::Impl>();
  impl->config = c;
  impl->stats = s;
  impl->model = detail::ActModel(c);
  impl->model->eval();
  impl->refresh_stat_tensors();
  return impl;
}

void ActPolicy::Impl::refresh_stat_tensors() {
  auto t = [](const std::vector<float>& v) { return torch::tensor(v, torch::kFloat32); };
  state_mean = t(stats.state_mean);
  state_std = t(stats.state_std);
  action_mean = t(stats.action_mean);
  action_std = t(stats.action_std);
  image_mean.clear();
  image_std.clear();
  for (const auto& cam : config.cameras) {
    const auto& m = stats.image_mean.at(cam);
    const auto& sd = stats.image_std.at(cam);
    image_mean.push_back(torch::tensor(std::vector<float>(m.begin(), m.end())).view({1, 3, 1, 1}));
    image_std.push_back(torch::tensor(std::vector<float>(sd.begin(), sd.end())).view({1, 3, 1, 1}));
  }
}

// Copies named tensors into the model; every model tensor must be given with its exact shape.
void load_tensors(detail::ActModelImpl& model,
                  const std::function<const torch::Tensor*(const std::string&)>& lookup,
                  const std::string& where) {
  torch::NoGradGuard no_grad;
  for (auto& [name, tensor] : model.state_tensors()) {
    const torch::Tensor* src = lookup(name);
    if (src == nullptr)
      throw std::runtime_error(where + ": missing tensor model." + name + " " +
                               shape_text(tensor.sizes().vec()));
    if (src->sizes() != tensor.sizes())
      throw std::runtime_error(where + ": model." + name + " is " + shape_text(src->sizes().vec()) +
                               " in the file, the model needs " + shape_text(tensor.sizes().vec()));
    tensor.copy_(*src);
  }
}

ActPolicy ActPolicy::create(const ActConfig& config, const NormStats& stats, std::uint64_t seed,
                            const std::string& backbone_weights) {
  config.validate();
  check_stats(config, stats, "statistics");
  torch::manual_seed(seed);
  auto impl = make_impl(config, stats);
  if (!backbone_weights.empty()) {
    const auto file = SafetensorsFile::read(backbone_weights);
    std::map<std::string, torch::Tensor> tensors;
    for (const auto& t : file.tensors()) {
      auto name = t.name;
      for (const char* prefix : {"model.backbone.", "backbone.", "model."})
        if (name.rfind(prefix, 0) == 0) {
          name = name.substr(std::string(prefix).size());
          break;
        }
      if (name.rfind("fc.", 0) == 0 || name.find("num_batches_tracked") != std::string::npos)
        continue;
      tensors[name] = tensor_of(file, t);
    }
    torch::NoGradGuard no_grad;
    for (auto& [name, tensor] : impl->model->state_tensors()) {
      if (name.rfind("backbone.", 0) != 0) continue;
      const auto key = name.substr(9);
      const auto it = tensors.find(key);
      if (it == tensors.end())
        throw std::runtime_error(backbone_weights + ": missing backbone tensor " + key);
      if (it->second.sizes() != tensor.sizes())
        throw std::runtime_error(backbone_weights + ": " + key + " is " +
                                 shape_text(it->second.sizes().vec()) + ", the backbone needs " +
                                 shape_text(tensor.sizes().vec()) +
                                 " (backbone_width must be 64 for torchvision weights)");
      tensor.copy_(it->second);
    }
  }
  return ActPolicy(std::move(impl));
}

// ---- save / load -----------------------------------------------------------------------------

namespace {
TensorToWrite to_write(const std::string& name, const torch::Tensor& t) {
  auto c = t.detach().to(torch::kCPU).to(torch::kFloat32).contiguous();
  TensorToWrite w;
  w.name = name;
  w.shape = c.sizes().vec();
  w.values.assign(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  return w;
}
TensorToWrite vec_write(const std::string& name, const std::vector<float>& v,
                        std::vector<std::int64_t> shape) {
  return {name, std::move(shape), v};
}
}  // namespace

namespace {
void write_text(const fs::path& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
  f.close();
  if (!f) throw std::runtime_error(path.string() + ": write failed (disk full?)");
}
}  // namespace

void ActPolicy::save(const std::string& dir) const {
  fs::create_directories(dir);
  const auto& c = impl_->config;
  const auto& s = impl_->stats;
  std::vector<TensorToWrite> model;
  for (auto& [name, t] : impl_->model->state_tensors())
    model.push_back(to_write("model." + name, t));
  write_safetensors((fs::path(dir) / "model.safetensors").string(), model);
  std::vector<TensorToWrite> norm = {
      vec_write("observation.state.mean", s.state_mean, {c.state_dim}),
      vec_write("observation.state.std", s.state_std, {c.state_dim}),
      vec_write("action.mean", s.action_mean, {c.action_dim}),
      vec_write("action.std", s.action_std, {c.action_dim})};
  for (const auto& cam : c.cameras) {
    const auto& m = s.image_mean.at(cam);
    const auto& sd = s.image_std.at(cam);
    norm.push_back(vec_write(image_key(cam) + ".mean", {m.begin(), m.end()}, {3, 1, 1}));
    norm.push_back(vec_write(image_key(cam) + ".std", {sd.begin(), sd.end()}, {3, 1, 1}));
  }
  write_safetensors((fs::path(dir) / kNormalizerFile).string(), norm);
  write_safetensors((fs::path(dir) / kUnnormalizerFile).string(),
                    {vec_write("action.mean", s.action_mean, {c.action_dim}),
                     vec_write("action.std", s.action_std, {c.action_dim})});
  write_text(fs::path(dir) / "config.json", to_lerobot_config(c).dump(2) + "\n");
  write_text(
      fs::path(dir) / "avaloha.json",
      json({{"backbone_width", c.backbone_width}, {"frozen_backbone_norm", c.frozen_backbone_norm}})
              .dump(2) +
          "\n");
}

ActPolicy ActPolicy::load(const std::string& dir) {
  const fs::path d(dir);
  const auto cfg_path = (d / "config.json").string();
  if (!fs::is_directory(d))
    throw std::runtime_error(dir +
                             " is not a checkpoint folder (config.json + model.safetensors), " +
                             "e.g. .../checkpoints/last/pretrained_model");
  if (!fs::exists(cfg_path))
    throw std::runtime_error(cfg_path +
                             " cannot be read: give a checkpoint folder (config.json + "
                             "model.safetensors), e.g. .../checkpoints/last/pretrained_model");
  const json cj = hal::read_json_file(cfg_path, "checkpoint config");
  ActConfig c = from_lerobot_config(cj, cfg_path);
  c.backbone_width = 64;
  c.frozen_backbone_norm = true;
  // Our settings LeRobot's config has no field for; absent in a checkpoint LeRobot wrote.
  if (const auto ap = (d / "avaloha.json").string(); fs::exists(ap)) {
    const auto aj = hal::read_json_file(ap, "checkpoint settings");
    c.backbone_width = static_cast<int>(hal::int_field(aj, "backbone_width", 64, 1, 4096, ap));
    c.frozen_backbone_norm = hal::bool_field(aj, "frozen_backbone_norm", true, ap);
  }
  try {
    c.validate();
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(cfg_path + ": " + e.what());
  }
  const auto model_path = (d / "model.safetensors").string();
  const auto file = SafetensorsFile::read(model_path);
  std::map<std::string, torch::Tensor> tensors;
  std::map<std::string, torch::Tensor> old_norm;  // LeRobot <= 0.3: stats inside the model
  for (const auto& t : file.tensors()) {
    std::string name = t.name;
    if (const auto at = name.find("._orig_mod"); at != std::string::npos) name.erase(at, 10);
    auto value = tensor_of(file, t);
    // A diverged or damaged checkpoint would run and command NaN (the guard would hold forever).
    if (value.is_floating_point() && !torch::isfinite(value).all().item<bool>())
      throw std::runtime_error(model_path + ": tensor " + t.name +
                               " holds NaN or infinite values (a diverged or damaged checkpoint; "
                               "use an earlier one)");
    if (name.rfind("normalize_inputs.", 0) == 0 || name.rfind("normalize_targets.", 0) == 0 ||
        name.rfind("unnormalize_outputs.", 0) == 0) {
      old_norm[name] = value;
      continue;
    }
    if (name.rfind("model.", 0) != 0)
      throw std::runtime_error(model_path + ": unexpected tensor " + name +
                               " (not under model., not a normalisation buffer)");
    tensors[name.substr(6)] = value;
  }
  // Statistics: the processor files (LeRobot >= 0.4) or the in-model buffers (<= 0.3).
  NormStats s;
  std::map<std::string, torch::Tensor> stat;
  const auto norm_path = d / kNormalizerFile;
  if (fs::exists(norm_path)) {
    const auto nf = SafetensorsFile::read(norm_path.string());
    for (const auto& t : nf.tensors())
      if (t.dtype == "F32" || t.dtype == "F64") stat[t.name] = tensor_of(nf, t);
    const auto post = d / kUnnormalizerFile;
    if (fs::exists(post)) {
      const auto pf = SafetensorsFile::read(post.string());
      for (const auto& t : pf.tensors())
        if (!stat.count(t.name)) stat[t.name] = tensor_of(pf, t);
    }
  } else {
    for (const auto& [name, v] : old_norm) {
      // normalize_inputs.buffer_observation_state.mean -> observation.state.mean
      auto rest = name.substr(name.find('.') + 1);
      if (rest.rfind("buffer_", 0) != 0) continue;
      rest = rest.substr(7);
      const auto dot = rest.rfind('.');
      auto feature = rest.substr(0, dot);
      const auto statname = rest.substr(dot + 1);
      if (feature == "observation_state")
        feature = "observation.state";
      else if (feature == "action")
        feature = "action";
      else if (feature.rfind("observation_images_", 0) == 0)
        feature = "observation.images." + feature.substr(19);
      if (!stat.count(feature + "." + statname)) stat[feature + "." + statname] = v;
    }
  }
  auto vec = [&](const std::string& key, std::size_t n) {
    const auto it = stat.find(key);
    if (it == stat.end())
      throw std::runtime_error(dir + ": missing normalisation statistics " + key + " (looked in " +
                               kNormalizerFile + " and in model.safetensors)");
    if (static_cast<std::size_t>(it->second.numel()) != n)
      throw std::runtime_error(dir + ": " + key + " has " + std::to_string(it->second.numel()) +
                               " values, the model needs " + std::to_string(n));
    auto t = it->second.contiguous();
    return std::vector<float>(t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
  };
  s.state_mean = vec("observation.state.mean", c.state_dim);
  s.state_std = vec("observation.state.std", c.state_dim);
  s.action_mean = vec("action.mean", c.action_dim);
  s.action_std = vec("action.std", c.action_dim);
  for (const auto& cam : c.cameras) {
    const auto m = vec(image_key(cam) + ".mean", 3);
    const auto sd = vec(image_key(cam) + ".std", 3);
    s.image_mean[cam] = {m[0], m[1], m[2]};
    s.image_std[cam] = {sd[0], sd[1], sd[2]};
  }
  check_stats(c, s, dir);
  auto impl = make_impl(c, s);
  std::set<std::string> used;
  load_tensors(
      *impl->model,
      [&](const std::string& name) -> const torch::Tensor* {
        const auto it = tensors.find(name);
        if (it == tensors.end()) return nullptr;
        used.insert(name);
        return &it->second;
      },
      model_path);
  for (const auto& [name, _] : tensors)
    if (!used.count(name))
      throw std::runtime_error(model_path + ": unexpected tensor model." + name +
                               " (the config builds no such parameter: n_decoder_layers, "
                               "use_vae or an environment-state input?)");
  return ActPolicy(std::move(impl));
}

// ---- inference -------------------------------------------------------------------------------

torch::Tensor ActPolicy::Impl::normalise_frame(const hal::FrameView& f, std::size_t camera) const {
  auto img =
      torch::from_blob(const_cast<std::uint8_t*>(f.rgb), {f.height, f.width, 3}, torch::kUInt8)
          .permute({2, 0, 1})
          .unsqueeze(0)
          .to(torch::kFloat32)
          .div(255.0);
  return (img - image_mean[camera]) / (image_std[camera] + 1e-8);
}

std::vector<float> ActPolicy::predict_chunk(std::span<const float> state,
                                            std::span<const hal::FrameView> frames) const {
  const auto& c = impl_->config;
  if (static_cast<int>(state.size()) != c.state_dim)
    throw std::invalid_argument("ACT: the state has " + std::to_string(state.size()) +
                                " values, the policy was trained on " +
                                std::to_string(c.state_dim));
  if (frames.size() != c.cameras.size())
    throw std::invalid_argument("ACT: " + std::to_string(frames.size()) + " frames for " +
                                std::to_string(c.cameras.size()) + " cameras");
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> images;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const auto& f = frames[i];
    if (f.rgb == nullptr || f.width != c.image_width || f.height != c.image_height)
      throw std::invalid_argument("ACT: camera " + c.cameras[i] + " gives " +
                                  std::to_string(f.width) + "x" + std::to_string(f.height) +
                                  ", the policy takes " + std::to_string(c.image_width) + "x" +
                                  std::to_string(c.image_height));
    images.push_back(impl_->normalise_frame(f, i));
  }
  auto st = torch::tensor(std::vector<float>(state.begin(), state.end())).unsqueeze(0);
  st = (st - impl_->state_mean) / (impl_->state_std + 1e-8);
  const auto out = impl_->model->forward(st, images);
  auto actions = (out.actions.squeeze(0) * impl_->action_std + impl_->action_mean).contiguous();
  return std::vector<float>(actions.data_ptr<float>(), actions.data_ptr<float>() + actions.numel());
}

}  // namespace avaloha::act
