// One recorded observation through an ACT policy, and a checkpoint folder described (torch stays
// behind ActPolicy).
#include "host/act/inspect.hpp"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

#include "hal/json_file.hpp"
#include "host/act/lerobot_config.hpp"
#include "host/act/safetensors.hpp"
#include "host/act/train.hpp"
#include "host/episode_reader.hpp"

namespace avaloha::act {

namespace fs = std::filesystem;
using json = nlohmann::json;

RecordedObservation observation_from_episode(const std::string& episode, const ActConfig& c,
                                             std::int64_t tick) {
  host::EpisodeReader r(episode);
  if (tick < 0 || tick >= r.ticks())
    throw std::runtime_error(episode + " has ticks 0.." + std::to_string(r.ticks() - 1) + ", not " +
                             std::to_string(tick));
  if (r.joints() != c.state_dim || r.joints() != c.action_dim)
    throw std::runtime_error(episode + " has " + std::to_string(r.joints()) +
                             " joints, the policy takes " + std::to_string(c.state_dim) +
                             " (3-arm data is 21, the 2-arm re-render 14)");
  RecordedObservation o;
  const auto j = static_cast<std::size_t>(r.joints());
  const auto row = static_cast<std::size_t>(tick) * j;
  o.state.assign(r.qpos().begin() + static_cast<std::ptrdiff_t>(row),
                 r.qpos().begin() + static_cast<std::ptrdiff_t>(row + j));
  o.recorded_rows = static_cast<int>(std::min<std::int64_t>(c.chunk_size, r.ticks() - tick));
  o.recorded_actions.assign(
      r.action().begin() + static_cast<std::ptrdiff_t>(row),
      r.action().begin() + static_cast<std::ptrdiff_t>(row + j * o.recorded_rows));
  std::vector<std::uint8_t> rgb;
  for (const auto& cam : c.cameras) {
    if (std::find(r.cameras().begin(), r.cameras().end(), cam) == r.cameras().end()) {
      std::string have;
      for (const auto& h : r.cameras())
        have += " " + h;
      throw std::runtime_error(episode + " has no camera " + cam +
                               " (it has:" + (have.empty() ? " none" : have) + ")");
    }
    int w = 0, h = 0;
    r.frame(cam, tick, rgb, w, h);
    std::vector<std::uint8_t> out(static_cast<std::size_t>(c.image_height) * c.image_width * 3);
    resize_rgb(rgb.data(), w, h, out.data(), c.image_width, c.image_height);
    o.frames.push_back(std::move(out));
  }
  return o;
}

namespace {
// Every tensor of a state file: name -> {shape, dtype}.
json stat_file(const fs::path& path) {
  json out = json::object();
  const auto f = SafetensorsFile::read(path.string());
  for (const auto& t : f.tensors())
    out[t.name] = {{"shape", t.shape}, {"dtype", t.dtype}};
  return out;
}
}  // namespace

json describe_checkpoint(const std::string& dir) {
  const auto policy = ActPolicy::load(dir);  // refuses what a run would refuse
  const auto& c = policy.config();
  const fs::path d(dir);
  json steps = json::object();
  json stats = json::object();
  for (const char* name : {kPreprocessorJson, kPostprocessorJson}) {
    if (!fs::exists(d / name)) continue;
    const auto pj = hal::read_json_file((d / name).string(), "processor pipeline");
    json list = json::array();
    for (const auto& st : pj.value("steps", json::array())) {
      json e = {{"registry_name", st.value("registry_name", st.value("class", std::string("?")))}};
      if (st.contains("state_file") && st["state_file"].is_string()) {
        e["state_file"] = st["state_file"];
        const auto sp = d / st["state_file"].get<std::string>();
        if (fs::exists(sp)) stats[st["state_file"].get<std::string>()] = stat_file(sp);
      }
      list.push_back(e);
    }
    steps[name] = list;
  }
  const auto why_not = policy.lerobot_incompatibility();
  json cams = json::array();
  for (const auto& cam : c.cameras)
    cams.push_back({{"name", cam},
                    {"feature", camera_feature_key(cam)},
                    {"mean", policy.stats().image_mean.at(cam)},
                    {"std", policy.stats().image_std.at(cam)}});
  // config.json's fields as LeRobot names them, and what only avaloha knows beside them.
  json out = to_lerobot_config(c, why_not.empty());
  out.update({{"checkpoint", dir},
              {"lerobot_loadable", why_not.empty()},
              {"lerobot_incompatibility", why_not},
              {"parameters", policy.parameter_count()},
              {"state_dim", c.state_dim},
              {"action_dim", c.action_dim},
              {"backbone_width", c.backbone_width},
              {"frozen_backbone_norm", c.frozen_backbone_norm},
              {"image", {c.image_height, c.image_width}},
              {"cameras", cams},
              {"eps", policy.stats().eps},
              {"pipelines", steps},
              {"statistics", stats}});
  return out;
}

}  // namespace avaloha::act
