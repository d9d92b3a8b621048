// ACT's configuration without libtorch: checks, the camera configurations, and LeRobot's
// config.json and processor pipelines (so the sanitizer and fuzz builds cover what a user's file
// can hold).
#include <map>
#include <optional>
#include <set>
#include <stdexcept>

#include "hal/json_file.hpp"
#include "host/act/lerobot_config.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::act {

using json = nlohmann::json;

namespace {
constexpr std::array<float, 3> kImagenetMean = {0.485f, 0.456f, 0.406f};
constexpr std::array<float, 3> kImagenetStd = {0.229f, 0.224f, 0.225f};

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("ACT config: " + what);
}

std::string image_key(const std::string& cam) {
  return camera_feature_key(cam);
}
}  // namespace

std::string camera_feature_key(const std::string& camera) {
  return camera.rfind("observation.", 0) == 0 ? camera : "observation.images." + camera;
}

void ActConfig::validate() const {
  require(state_dim > 0 && state_dim <= 64, "state_dim must be 1..64");
  require(action_dim > 0 && action_dim <= 64, "action_dim must be 1..64");
  require(chunk_size > 0 && chunk_size <= 1000, "chunk_size must be 1..1000");
  require(n_action_steps > 0 && n_action_steps <= chunk_size,
          "n_action_steps must be 1..chunk_size (" + std::to_string(chunk_size) + ")");
  require(!temporal_ensemble_coeff || n_action_steps == 1,
          "temporal ensembling needs n_action_steps = 1 (LeRobot refuses it otherwise)");
  require(dim_model > 0 && n_heads > 0 && dim_model % n_heads == 0,
          "dim_model must be a positive multiple of n_heads");
  require(dim_model % 2 == 0, "dim_model must be even (the 2-D sinusoid splits it in halves)");
  require(dim_feedforward > 0, "dim_feedforward must be > 0");
  require(n_encoder_layers > 0 && n_decoder_layers > 0 && (!use_vae || n_vae_encoder_layers > 0),
          "encoder, decoder (and VAE encoder) need at least one layer");
  require(latent_dim > 0, "latent_dim must be > 0");
  require(dropout >= 0 && dropout < 1, "dropout must be in [0, 1)");
  require(feedforward_activation == "relu" || feedforward_activation == "gelu",
          "feedforward_activation must be relu or gelu");
  require(backbone_width >= 4 && backbone_width <= 128, "backbone_width must be 4..128");
  require(!cameras.empty(), "needs at least one camera");
  require(image_height >= 32 && image_width >= 32, "images must be at least 32x32");
  std::set<std::string> unique(cameras.begin(), cameras.end());
  require(unique.size() == cameras.size(), "a camera is listed twice");
}

NormStats NormStats::imagenet_images(const std::vector<std::string>& cameras) {
  NormStats s;
  for (const auto& c : cameras) {
    s.image_mean[c] = kImagenetMean;
    s.image_std[c] = kImagenetStd;
  }
  return s;
}

std::vector<std::string> cameras_of_configuration(const std::string& name) {
  auto cams = protocol::cameras_of_configuration(name);
  if (cams.empty()) {
    std::string known;
    const auto all = protocol::camera_configurations();
    for (std::size_t i = 0; i < all.size(); ++i)
      known += (i == 0 ? "" : i + 1 == all.size() ? " or " : ", ") + std::string(all[i]);
    throw std::invalid_argument("camera configuration '" + name + "': use " + known);
  }
  return cams;
}

bool configuration_uses_av(const std::string& name) {
  for (const auto& c : cameras_of_configuration(name))
    for (const auto& d : protocol::cameras())
      if (d.name == c && d.on_av_arm) return true;
  return false;
}

// ---- config.json (LeRobot's draccus encoding) ------------------------------------------------

json to_lerobot_config(const ActConfig& c, bool lerobot_loadable) {
  json in = json::object();
  in["observation.state"] = {{"type", "STATE"}, {"shape", {c.state_dim}}};
  for (const auto& cam : c.cameras)
    in[image_key(cam)] = {{"type", "VISUAL"}, {"shape", {3, c.image_height, c.image_width}}};
  json j = {{"type", lerobot_loadable ? "act" : "avaloha_act"},
            {"n_obs_steps", 1},
            {"input_features", in},
            {"output_features", {{"action", {{"type", "ACTION"}, {"shape", {c.action_dim}}}}}},
            {"device", "cpu"},
            {"use_amp", false},
            {"normalization_mapping",
             {{"VISUAL", "MEAN_STD"}, {"STATE", "MEAN_STD"}, {"ACTION", "MEAN_STD"}}},
            {"chunk_size", c.chunk_size},
            {"n_action_steps", c.n_action_steps},
            {"vision_backbone", "resnet18"},
            {"pretrained_backbone_weights", nullptr},
            {"replace_final_stride_with_dilation", false},
            {"pre_norm", c.pre_norm},
            {"dim_model", c.dim_model},
            {"n_heads", c.n_heads},
            {"dim_feedforward", c.dim_feedforward},
            {"feedforward_activation", c.feedforward_activation},
            {"n_encoder_layers", c.n_encoder_layers},
            {"n_decoder_layers", c.n_decoder_layers},
            {"use_vae", c.use_vae},
            {"latent_dim", c.latent_dim},
            {"n_vae_encoder_layers", c.n_vae_encoder_layers},
            {"temporal_ensemble_coeff",
             c.temporal_ensemble_coeff ? json(*c.temporal_ensemble_coeff) : json(nullptr)},
            {"dropout", c.dropout},
            {"kl_weight", c.kl_weight},
            {"optimizer_lr", c.lr},
            {"optimizer_weight_decay", c.weight_decay},
            {"optimizer_lr_backbone", c.lr_backbone}};
  return j;
}

namespace {
ActConfig read_lerobot_config(const json& j, const std::string& where) {
  auto bad = [&](const std::string& why) { return std::runtime_error(where + ": " + why); };
  const auto policy_type = j.value("type", std::string());
  if (policy_type != "act" && policy_type != "avaloha_act")
    throw bad("\"type\" is " + j.value("type", std::string("missing")) + ", not act");
  ActConfig c;
  auto num = [&](const char* key, auto& field) {
    if (!j.contains(key)) return;
    using T = std::decay_t<decltype(field)>;
    const auto& v = j[key];
    // draccus types some of LeRobot's flags as int (0 / 1): read those as booleans.
    if constexpr (std::is_same_v<T, bool>) {
      if (v.is_number_integer() && (v.get<std::int64_t>() == 0 || v.get<std::int64_t>() == 1)) {
        field = v.get<std::int64_t>() == 1;
        return;
      }
    }
    try {
      field = v.get<T>();
    } catch (const json::exception&) {
      throw bad(std::string("\"") + key + "\" has the wrong type (" + v.dump() + ")");
    }
  };
  num("chunk_size", c.chunk_size);
  num("n_action_steps", c.n_action_steps);
  num("dim_model", c.dim_model);
  num("n_heads", c.n_heads);
  num("dim_feedforward", c.dim_feedforward);
  num("feedforward_activation", c.feedforward_activation);
  num("n_encoder_layers", c.n_encoder_layers);
  num("n_decoder_layers", c.n_decoder_layers);
  num("use_vae", c.use_vae);
  num("latent_dim", c.latent_dim);
  num("n_vae_encoder_layers", c.n_vae_encoder_layers);
  num("dropout", c.dropout);
  num("kl_weight", c.kl_weight);
  num("pre_norm", c.pre_norm);
  num("optimizer_lr", c.lr);
  num("optimizer_lr_backbone", c.lr_backbone);
  num("optimizer_weight_decay", c.weight_decay);
  if (j.contains("temporal_ensemble_coeff") && !j["temporal_ensemble_coeff"].is_null())
    c.temporal_ensemble_coeff = j["temporal_ensemble_coeff"].get<double>();
  if (j.value("vision_backbone", std::string("resnet18")) != "resnet18")
    throw bad("vision_backbone " + j["vision_backbone"].get<std::string>() +
              ": only resnet18 is built here");
  bool dilation = false;
  num("replace_final_stride_with_dilation", dilation);
  if (dilation)
    throw bad("replace_final_stride_with_dilation is not supported (stride-32 maps only)");
  if (j.value("n_obs_steps", 1) != 1) throw bad("n_obs_steps must be 1 (as LeRobot requires)");
  if (j.contains("normalization_mapping"))
    for (const auto& [k, v] : j["normalization_mapping"].items())
      if (v != "MEAN_STD" && !(k != "VISUAL" && k != "STATE" && k != "ACTION"))
        throw bad("normalization_mapping." + k + " is " + v.dump() + "; only MEAN_STD is built");
  if (!j.contains("input_features") || !j["input_features"].is_object())
    throw bad("no input_features (a hydra-era checkpoint? convert it with LeRobot first)");
  c.cameras.clear();
  bool have_state = false;
  for (const auto& [key, f] : j["input_features"].items()) {
    const auto shape = f.value("shape", std::vector<int>{});
    const auto type = f.value("type", std::string());
    if (key == "observation.state") {
      if (shape.size() != 1) throw bad("observation.state shape must be [D]");
      c.state_dim = shape[0];
      have_state = true;
    } else if (key.rfind("observation.images.", 0) == 0 || type == "VISUAL") {
      if (shape.size() != 3 || shape[0] != 3)
        throw bad(key + " shape must be [3, H, W], got " + f["shape"].dump());
      if (!c.cameras.empty() && (shape[1] != c.image_height || shape[2] != c.image_width))
        throw bad(key + ": every camera must have the same shape (ACT)");
      c.image_height = shape[1];
      c.image_width = shape[2];
      c.cameras.push_back(key.rfind("observation.images.", 0) == 0 ? key.substr(19) : key);
    } else if (key == "observation.environment_state") {
      throw bad("observation.environment_state inputs are not supported");
    }
  }
  if (!have_state) throw bad("no observation.state input: the controller needs the joint state");
  const auto act = j.value("output_features", json::object()).value("action", json::object());
  const auto ashape = act.value("shape", std::vector<int>{});
  if (ashape.size() != 1) throw bad("output_features.action.shape must be [D]");
  c.action_dim = ashape[0];
  return c;
}
}  // namespace

ActConfig from_lerobot_config(const json& j, const std::string& where) {
  if (!j.is_object()) throw std::runtime_error(where + ": must be a JSON object");
  try {
    return read_lerobot_config(j, where);
  } catch (const json::exception& e) {  // a field of another type than LeRobot writes
    throw std::runtime_error(where + ": a field has the wrong type (" + hal::json_message(e) + ")");
  }
}

}  // namespace avaloha::act

// ---- processor pipelines (LeRobot >= 0.4) ------------------------------------------------------

namespace avaloha::act {

namespace {
json mean_std_norm_map() {
  return {{"VISUAL", "MEAN_STD"}, {"STATE", "MEAN_STD"}, {"ACTION", "MEAN_STD"}};
}
}  // namespace

json lerobot_pipeline(const ActConfig& c, bool preprocessor, double eps) {
  const auto cj = to_lerobot_config(c);
  const json device = {{"registry_name", "device_processor"},
                       {"config", {{"device", "cpu"}, {"float_dtype", nullptr}}}};
  if (preprocessor) {
    json features = cj["input_features"];
    features["action"] = cj["output_features"]["action"];
    return {
        {"name", "policy_preprocessor"},
        {"steps",
         {{{"registry_name", "rename_observations_processor"},
           {"config", {{"rename_map", json::object()}}}},
          {{"registry_name", "to_batch_processor"}, {"config", json::object()}},
          device,
          {{"registry_name", "normalizer_processor"},
           {"config", {{"eps", eps}, {"features", features}, {"norm_map", mean_std_norm_map()}}},
           {"state_file", kNormalizerStateFile}}}}};
  }
  return {
      {"name", "policy_postprocessor"},
      {"steps",
       {{{"registry_name", "unnormalizer_processor"},
         {"config",
          {{"eps", eps}, {"features", cj["output_features"]}, {"norm_map", mean_std_norm_map()}}},
         {"state_file", kUnnormalizerStateFile}},
        device}}};
}

NormaliserStep read_normaliser_step(const json& pipeline, const std::string& registry_name,
                                    const std::string& where) {
  auto bad = [&](const std::string& why) { return std::runtime_error(where + ": " + why); };
  if (!pipeline.is_object() || !pipeline.contains("steps") || !pipeline["steps"].is_array())
    throw bad("no \"steps\" list (not a LeRobot processor pipeline)");
  // Steps that do nothing to ACT's inputs here: renaming with an empty map, batching (predict adds
  // the batch dimension), the device (inference runs on the CPU), audio (ACT has no audio input).
  static const std::set<std::string> pass_through = {
      "rename_observations_processor", "to_batch_processor", "device_processor", "audio_processor"};
  std::optional<NormaliserStep> found;
  const auto& steps = pipeline["steps"];
  for (std::size_t i = 0; i < steps.size(); ++i) {
    const auto& st = steps[i];
    const std::string at = "step " + std::to_string(i);
    if (!st.is_object()) throw bad(at + " is not an object");
    if (!st.contains("registry_name") || !st["registry_name"].is_string()) {
      const auto cls = st.contains("class") && st["class"].is_string()
                           ? st["class"].get<std::string>()
                           : std::string("unnamed");
      throw bad(at + " is a custom class (" + cls +
                "): avaloha applies only LeRobot's registered steps; remove it or save the "
                "pipeline with registered ones");
    }
    const auto name = st["registry_name"].get<std::string>();
    const json config = st.value("config", json::object());
    if (!config.is_object()) throw bad(at + " (" + name + "): \"config\" is not an object");
    if (name == registry_name) {
      if (found)
        throw bad("two " + name + " steps (" + std::to_string(found->index) + ", " +
                  std::to_string(i) + "): avaloha applies one");
      NormaliserStep n;
      n.index = static_cast<int>(i);
      if (!st.contains("state_file") || !st["state_file"].is_string())
        throw bad(at + " (" + name + ") has no \"state_file\": its statistics are missing");
      n.state_file = st["state_file"].get<std::string>();
      if (n.state_file.empty() || n.state_file.find('/') != std::string::npos ||
          n.state_file.find('\\') != std::string::npos || n.state_file.rfind("..", 0) == 0)
        throw bad(at + " (" + name + "): state_file '" + n.state_file +
                  "' must be a file name in the checkpoint folder");
      if (config.contains("eps")) {
        if (!config["eps"].is_number() || !(config["eps"].get<double>() >= 0) ||
            config["eps"].get<double>() > 1)
          throw bad(at + " (" + name + "): eps must be a number in [0, 1]");
        n.eps = config["eps"].get<double>();
      }
      if (config.contains("norm_map")) {
        if (!config["norm_map"].is_object())
          throw bad(at + " (" + name + "): norm_map is not an object");
        for (const auto& [type, mode] : config["norm_map"].items())
          if ((type == "VISUAL" || type == "STATE" || type == "ACTION") && mode != "MEAN_STD")
            throw bad(at + " (" + name + "): norm_map." + type + " is " + mode.dump() +
                      "; only MEAN_STD is built");
      }
      if (config.contains("normalize_observation_keys") &&
          !config["normalize_observation_keys"].is_null())
        throw bad(at + " (" + name +
                  "): normalize_observation_keys (normalising only some inputs) is not built");
      found = n;
      continue;
    }
    if (!pass_through.count(name)) {
      if (name == "normalizer_processor" || name == "unnormalizer_processor")
        throw bad(at + " is " + name + ", which does not belong in this pipeline (is " +
                  "policy_preprocessor.json swapped with policy_postprocessor.json?)");
      throw bad(at + " is " + name +
                ", a step avaloha does not apply (it applies rename with an empty map, "
                "to_batch, device, audio and the (un)normaliser)");
    }
    if (st.contains("state_file"))
      throw bad(at + " (" + name + ") has a state file avaloha would not apply");
    if (name == "rename_observations_processor" && config.contains("rename_map") &&
        !(config["rename_map"].is_object() && config["rename_map"].empty()))
      throw bad(at + " renames observations (" + config["rename_map"].dump() +
                "): avaloha takes the policy's feature names as they are in config.json; "
                "rename the cameras in config.json instead");
  }
  if (!found) throw bad("no " + registry_name + " step: the statistics cannot be found");
  return *found;
}

}  // namespace avaloha::act
