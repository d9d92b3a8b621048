// `avaloha act predict` (the raw chunk of one recorded observation, without the loop's guard)
// and `avaloha act info` (what a checkpoint folder holds and whether LeRobot can load it).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "common.hpp"
#include "host/act/inspect.hpp"
#include "host/act/policy.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct PredictOptions {
  std::string checkpoint, episode, out;
  std::int64_t tick = 0;
  int threads = 2;
  bool module = false, json_out = false;
};

json rows_of(const std::vector<float>& v, int cols, int rows) {
  json out = json::array();
  for (int r = 0; r < rows; ++r)
    out.push_back(std::vector<float>(v.begin() + static_cast<std::ptrdiff_t>(r) * cols,
                                     v.begin() + static_cast<std::ptrdiff_t>(r + 1) * cols));
  return out;
}

int run_predict(const PredictOptions& o) {
  act::ActPolicy::set_threads(o.threads);
  auto policy = act::ActPolicy::load(o.checkpoint);
  policy.set_inference_plan(!o.module);
  const auto& c = policy.config();
  const auto obs = act::observation_from_episode(o.episode, c, o.tick);
  std::vector<hal::FrameView> views;
  for (const auto& f : obs.frames)
    views.push_back({f.data(), c.image_width, c.image_height, 0, 0});
  const auto chunk = policy.predict(obs.state, views);
  const int a = c.action_dim;
  double err = 0;
  for (int i = 0; i < obs.recorded_rows * a; ++i)
    err += std::fabs(chunk.actions[static_cast<std::size_t>(i)] -
                     obs.recorded_actions[static_cast<std::size_t>(i)]);
  const double mean_err = obs.recorded_rows > 0 ? err / (obs.recorded_rows * a) : 0.0;
  if (!o.out.empty()) {
    if (const auto parent = fs::path(o.out).parent_path(); !parent.empty())
      fs::create_directories(parent);
    std::ofstream f(o.out);
    f << "row";
    for (int k = 0; k < a; ++k)
      f << ",action_" << k;
    for (int k = 0; k < a; ++k)
      f << ",normalised_" << k;
    f << "\n";
    char num[32];
    for (int r = 0; r < c.chunk_size; ++r) {
      f << r;
      for (const auto* v : {&chunk.actions, &chunk.normalised})
        for (int k = 0; k < a; ++k) {
          std::snprintf(num, sizeof num, ",%.9g", (*v)[static_cast<std::size_t>(r * a + k)]);
          f << num;
        }
      f << "\n";
    }
    f.close();
    if (!f) throw std::runtime_error(o.out + ": write failed (disk full?)");
  }
  if (o.json_out) {
    print_json({{"checkpoint", o.checkpoint},
                {"episode", o.episode},
                {"tick", o.tick},
                {"computation", o.module ? "module" : "inference_plan"},
                {"cameras", c.cameras},
                {"chunk_size", c.chunk_size},
                {"action_dim", a},
                {"state", obs.state},
                {"actions", rows_of(chunk.actions, a, c.chunk_size)},
                {"normalised", rows_of(chunk.normalised, a, c.chunk_size)},
                {"recorded_actions", rows_of(obs.recorded_actions, a, obs.recorded_rows)},
                {"mean_abs_error_vs_recorded", mean_err},
                {"out", o.out}});
    return 0;
  }
  std::printf("avaloha act predict: tick %lld of %s, %zu camera(s), chunk %d x %d (%s)\n",
              static_cast<long long>(o.tick), o.episode.c_str(), c.cameras.size(), c.chunk_size, a,
              o.module ? "the training module's forward" : "the inference plan");
  const int show = std::min(c.chunk_size, 5);
  for (int r = 0; r < show; ++r) {
    std::printf("  row %2d:", r);
    for (int k = 0; k < std::min(a, 8); ++k)
      std::printf(" %+.4f", chunk.actions[static_cast<std::size_t>(r * a + k)]);
    std::printf("%s\n", a > 8 ? " ..." : "");
  }
  std::printf("  mean |chunk - recorded action| over %d rows: %.4f (joint units)\n",
              obs.recorded_rows, mean_err);
  if (!o.out.empty()) std::printf("  every row (joint units and normalised): %s\n", o.out.c_str());
  return 0;
}

int run_info(const std::string& dir, bool json_out) {
  const auto j = act::describe_checkpoint(dir);
  if (json_out) {
    print_json(j);
    return 0;
  }
  std::cout << "checkpoint " << dir << "\n  type " << j["type"].get<std::string>() << ", "
            << j["parameters"].get<std::int64_t>() << " trainable parameters\n  LeRobot: "
            << (j["lerobot_loadable"].get<bool>()
                    ? std::string("loads it (ACTPolicy.from_pretrained + the two pipelines)")
                    : "cannot load it: " + j["lerobot_incompatibility"].get<std::string>())
            << "\n  model: d " << j["dim_model"] << ", " << j["n_heads"] << " heads, FF "
            << j["dim_feedforward"] << ", " << j["n_encoder_layers"] << " encoder / "
            << j["n_decoder_layers"] << " decoder / " << j["n_vae_encoder_layers"]
            << " VAE layers, ResNet-18 width " << j["backbone_width"]
            << (j["frozen_backbone_norm"].get<bool>() ? " (frozen batch norm)"
                                                      : " (learned batch norm)")
            << "\n  chunk " << j["chunk_size"] << ", n_action_steps " << j["n_action_steps"]
            << ", state " << j["state_dim"] << ", action " << j["action_dim"] << ", images "
            << j["image"][0] << "x" << j["image"][1] << "\n  cameras:";
  for (const auto& c : j["cameras"])
    std::cout << " " << c["name"].get<std::string>();
  std::cout << "\n";
  for (const auto& [file, steps] : j["pipelines"].items()) {
    std::cout << "  " << file << ":";
    for (const auto& s : steps)
      std::cout << " " << s["registry_name"].get<std::string>();
    std::cout << "\n";
  }
  for (const auto& [file, tensors] : j["statistics"].items()) {
    std::cout << "  " << file << ": " << tensors.size() << " statistics (";
    int n = 0;
    for (const auto& [name, _] : tensors.items())
      std::cout << (n++ ? ", " : "") << name;
    std::cout << ")\n";
  }
  return 0;
}

}  // namespace

void register_act(CLI::App& app) {
  auto* act = app.add_subcommand("act", summary("act"));
  act->require_subcommand(1);
  auto p = std::make_shared<PredictOptions>();
  auto* pc = act->add_subcommand(
      "predict",
      "the raw chunk (joint units and normalised) of one recorded observation, without the "
      "loop's guard; compared with the recorded actions");
  pc->add_option("--checkpoint", p->checkpoint, "checkpoint folder (.../pretrained_model)")
      ->required();
  pc->add_option("--episode", p->episode, "episode_*.hdf5 to take the observation from")
      ->required();
  pc->add_option("--tick", p->tick, "which tick's observation")->capture_default_str();
  pc->add_option("--out", p->out, "write every row as CSV (action_*, normalised_*)");
  pc->add_option("--threads", p->threads, "torch intra-op threads")->capture_default_str();
  pc->add_flag("--module", p->module,
               "compute with the training module's forward (as LeRobot does) instead of the "
               "inference plan");
  pc->add_flag("--json", p->json_out, "print the chunk as JSON");
  pc->callback([p] { run_subcommand("act predict", [&] { return run_predict(*p); }); });

  auto dir = std::make_shared<std::string>();
  auto info_json = std::make_shared<bool>(false);
  auto* ic = act->add_subcommand(
      "info",
      "what a checkpoint holds: config, cameras, statistics, pipelines, parameters, and "
      "whether LeRobot can load it");
  ic->add_option("checkpoint", *dir, "checkpoint folder (.../pretrained_model)")->required();
  ic->add_flag("--json", *info_json, "print as JSON");
  ic->callback(
      [dir, info_json] { run_subcommand("act info", [&] { return run_info(*dir, *info_json); }); });
}

}  // namespace avaloha::cli
