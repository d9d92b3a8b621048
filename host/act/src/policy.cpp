// The ACT policy: configuration, statistics, LeRobot's checkpoint layout (config.json,
// model.safetensors, processor safetensors), and chunk prediction from HAL frames.
#include "host/act/policy.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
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

std::string image_key(const std::string& cam) {
  return camera_feature_key(cam);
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

std::string ActPolicy::lerobot_incompatibility() const {
  const auto& c = impl_->config;
  if (c.backbone_width != 64)
    return "its ResNet-18 has width " + std::to_string(c.backbone_width) +
           ", and LeRobot's config can only build torchvision's (width 64)";
  return "";
}

namespace {
// Every statistic as the (un)normaliser's state file holds it: "<feature>.<stat>" -> tensor.
std::vector<TensorToWrite> stat_tensors(const ActConfig& c, const NormStats& s) {
  std::vector<TensorToWrite> t = {vec_write("observation.state.mean", s.state_mean, {c.state_dim}),
                                  vec_write("observation.state.std", s.state_std, {c.state_dim}),
                                  vec_write("action.mean", s.action_mean, {c.action_dim}),
                                  vec_write("action.std", s.action_std, {c.action_dim})};
  for (const auto& cam : c.cameras) {
    const auto& m = s.image_mean.at(cam);
    const auto& sd = s.image_std.at(cam);
    t.push_back(vec_write(camera_feature_key(cam) + ".mean", {m.begin(), m.end()}, {3, 1, 1}));
    t.push_back(vec_write(camera_feature_key(cam) + ".std", {sd.begin(), sd.end()}, {3, 1, 1}));
  }
  for (const auto& [name, e] : s.extra)
    t.push_back(vec_write(name, e.values, e.shape));
  return t;
}
}  // namespace

void ActPolicy::save(const std::string& dir) const {
  fs::create_directories(dir);
  const auto& c = impl_->config;
  const auto why_not = lerobot_incompatibility();
  std::vector<TensorToWrite> model;
  for (auto& [name, t] : impl_->model->state_tensors())
    model.push_back(to_write("model." + name, t));
  write_safetensors((fs::path(dir) / "model.safetensors").string(), model);
  // Both pipelines' state files hold every statistic, as LeRobot's do (its unnormaliser is given
  // the whole dataset_stats).
  const auto stats = stat_tensors(c, impl_->stats);
  for (const bool pre : {true, false}) {
    const auto pipeline = lerobot_pipeline(c, pre, impl_->stats.eps);
    for (const auto& step : pipeline["steps"])
      if (step.contains("state_file"))
        write_safetensors((fs::path(dir) / step["state_file"].get<std::string>()).string(), stats);
    write_text(fs::path(dir) / (pre ? kPreprocessorJson : kPostprocessorJson),
               pipeline.dump(2) + "\n");
  }
  write_text(fs::path(dir) / "config.json", to_lerobot_config(c, why_not.empty()).dump(2) + "\n");
  json extra = {{"backbone_width", c.backbone_width},
                {"frozen_backbone_norm", c.frozen_backbone_norm},
                {"lerobot_loadable", why_not.empty()}};
  if (!why_not.empty()) extra["lerobot_incompatibility"] = why_not;
  write_text(fs::path(dir) / "avaloha.json", extra.dump(2) + "\n");
}

namespace {
using StatMap = std::map<std::string, std::pair<std::vector<std::int64_t>, std::vector<float>>>;

// A state file's statistics (every numeric dtype, as float32), file name checked.
StatMap read_stat_file(const fs::path& path) {
  StatMap m;
  const auto f = SafetensorsFile::read(path.string());
  for (const auto& t : f.tensors())
    m[t.name] = {t.shape, f.floats(t)};
  return m;
}

// The (un)normaliser's statistics of a checkpoint folder: the pipeline JSON names the file (its
// step index may be anything); without the JSON (avaloha before it wrote one) the default name.
std::optional<StatMap> pipeline_stats(const fs::path& d, const char* json_name,
                                      const char* registry_name, const char* default_file,
                                      double* eps) {
  const auto jp = d / json_name;
  if (fs::exists(jp)) {
    const auto step = read_normaliser_step(hal::read_json_file(jp.string(), "processor pipeline"),
                                           registry_name, jp.string());
    const auto sp = d / step.state_file;
    if (!fs::exists(sp))
      throw std::runtime_error(jp.string() + ": step " + std::to_string(step.index) + " (" +
                               registry_name + ") names " + step.state_file +
                               ", which is not in the checkpoint folder");
    if (eps) *eps = step.eps;
    return read_stat_file(sp);
  }
  if (fs::exists(d / default_file)) return read_stat_file(d / default_file);
  return std::nullopt;
}
}  // namespace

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
  const auto ap = (d / "avaloha.json").string();
  if (fs::exists(ap)) {
    const auto aj = hal::read_json_file(ap, "checkpoint settings");
    c.backbone_width = static_cast<int>(hal::int_field(aj, "backbone_width", 64, 1, 4096, ap));
    c.frozen_backbone_norm = hal::bool_field(aj, "frozen_backbone_norm", true, ap);
  } else if (cj.value("type", std::string()) == "avaloha_act") {
    throw std::runtime_error(cfg_path +
                             ": \"type\" is avaloha_act but avaloha.json is missing beside it "
                             "(it holds the backbone width); copy the whole checkpoint folder");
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
  // Statistics: the pipelines' state files (LeRobot >= 0.4) or the in-model buffers (<= 0.3).
  // Inputs are normalised with the preprocessor's, actions unnormalised with the
  // postprocessor's, as LeRobot does.
  NormStats s;
  StatMap stat;
  std::string looked;
  auto pre =
      pipeline_stats(d, kPreprocessorJson, "normalizer_processor", kNormalizerStateFile, &s.eps);
  auto post = pipeline_stats(d, kPostprocessorJson, "unnormalizer_processor",
                             kUnnormalizerStateFile, nullptr);
  if (pre) {
    stat = *pre;
    looked = std::string(kPreprocessorJson) + "'s normalizer state file";
    // Inputs are normalised with the preprocessor's statistics only (LeRobot's normaliser has no
    // others); the actions come from the postprocessor's when it has them.
    if (post) {
      for (const auto& [k, v] : *post)
        if (k.rfind("action.", 0) == 0) stat[k] = v;
      looked += " and " + std::string(kPostprocessorJson) + "'s unnormalizer state file";
    }
  } else {
    looked = "model.safetensors (no processor files)";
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
      else if (feature == "observation_image")
        feature = "observation.image";
      else if (feature.rfind("observation_images_", 0) == 0)
        feature = "observation.images." + feature.substr(19);
      const auto key = feature + "." + statname;
      // The unnormaliser's action statistics win, as LeRobot unnormalises with those.
      if (!stat.count(key) || name.rfind("unnormalize_outputs.", 0) == 0) {
        auto t = v.contiguous();
        stat[key] = {v.sizes().vec(),
                     std::vector<float>(t.data_ptr<float>(), t.data_ptr<float>() + t.numel())};
      }
    }
  }
  std::set<std::string> used;
  auto vec = [&](const std::string& key, std::size_t n) {
    const auto it = stat.find(key);
    if (it == stat.end())
      throw std::runtime_error(dir + ": missing normalisation statistics " + key + " (looked in " +
                               looked + ")");
    if (it->second.second.size() != n)
      throw std::runtime_error(dir + ": " + key + " has " +
                               std::to_string(it->second.second.size()) +
                               " values, the model needs " + std::to_string(n));
    used.insert(key);
    return it->second.second;
  };
  s.state_mean = vec("observation.state.mean", c.state_dim);
  s.state_std = vec("observation.state.std", c.state_dim);
  s.action_mean = vec("action.mean", c.action_dim);
  s.action_std = vec("action.std", c.action_dim);
  for (const auto& cam : c.cameras) {
    const auto m = vec(camera_feature_key(cam) + ".mean", 3);
    const auto sd = vec(camera_feature_key(cam) + ".std", 3);
    s.image_mean[cam] = {m[0], m[1], m[2]};
    s.image_std[cam] = {sd[0], sd[1], sd[2]};
  }
  for (const auto& [k, v] : stat)
    if (!used.count(k)) s.extra[k] = {v.first, v.second};
  check_stats(c, s, dir);
  auto impl = make_impl(c, s);
  std::set<std::string> loaded;
  load_tensors(
      *impl->model,
      [&](const std::string& name) -> const torch::Tensor* {
        const auto it = tensors.find(name);
        if (it == tensors.end()) return nullptr;
        loaded.insert(name);
        return &it->second;
      },
      model_path);
  for (const auto& [name, _] : tensors)
    if (!loaded.count(name))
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
  return (img - image_mean[camera]) / (image_std[camera] + stats.eps);
}

void ActPolicy::set_inference_plan(bool on) {
  impl_->use_plan = on;
}

std::vector<float> ActPolicy::predict_chunk(std::span<const float> state,
                                            std::span<const hal::FrameView> frames) const {
  return predict(state, frames).actions;
}

ActPolicy::Chunk ActPolicy::predict(std::span<const float> state,
                                    std::span<const hal::FrameView> frames) const {
  const auto& c = impl_->config;
  const auto& s = impl_->stats;
  if (static_cast<int>(state.size()) != c.state_dim)
    throw std::invalid_argument("ACT: the state has " + std::to_string(state.size()) +
                                " values, the policy was trained on " +
                                std::to_string(c.state_dim));
  if (frames.size() != c.cameras.size())
    throw std::invalid_argument("ACT: " + std::to_string(frames.size()) + " frames for " +
                                std::to_string(c.cameras.size()) + " cameras");
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const auto& f = frames[i];
    if (f.rgb == nullptr || f.width != c.image_width || f.height != c.image_height)
      throw std::invalid_argument("ACT: camera " + c.cameras[i] + " gives " +
                                  std::to_string(f.width) + "x" + std::to_string(f.height) +
                                  ", the policy takes " + std::to_string(c.image_width) + "x" +
                                  std::to_string(c.image_height));
  }
  std::vector<float> st(state.size());
  for (std::size_t k = 0; k < st.size(); ++k)
    st[k] = static_cast<float>((state[k] - s.state_mean[k]) / (s.state_std[k] + s.eps));
  torch::Tensor out;  // (chunk, A), normalised
  if (impl_->use_plan) {
    std::lock_guard lock(impl_->plan_mutex);
    if (!impl_->plan) {
      std::vector<std::array<float, 3>> mean, sd;
      for (const auto& cam : c.cameras) {
        mean.push_back(s.image_mean.at(cam));
        sd.push_back(s.image_std.at(cam));
      }
      impl_->plan = std::make_unique<detail::InferencePlan>(*impl_->model, mean, sd, s.eps);
    }
    out = impl_->plan->forward(st, frames);
  } else {
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> images;
    for (std::size_t i = 0; i < frames.size(); ++i)
      images.push_back(impl_->normalise_frame(frames[i], i));
    out = impl_->model->forward(torch::tensor(st).unsqueeze(0), images).actions.squeeze(0);
  }
  Chunk chunk;
  const auto n = static_cast<std::size_t>(out.numel());
  const float* p = out.data_ptr<float>();
  chunk.normalised.assign(p, p + n);
  chunk.actions.resize(n);
  const auto a = static_cast<std::size_t>(c.action_dim);
  for (std::size_t i = 0; i < n; ++i)  // LeRobot's inverse: x * std + mean (no eps)
    chunk.actions[i] = chunk.normalised[i] * s.action_std[i % a] + s.action_mean[i % a];
  return chunk;
}

}  // namespace avaloha::act
