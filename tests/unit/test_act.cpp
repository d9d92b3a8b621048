// ACT in libtorch: LeRobot's parameter names, shapes and counts, the position embeddings, save ->
// load, LeRobot's older checkpoint layout, mismatches and bad inputs named, the statistics, and a
// tiny configuration that overfits one episode; a resumed training continues the same run.
#include <gtest/gtest.h>

#include <future>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "host/act/chunking.hpp"
#include "host/act/policy.hpp"
#include "host/act/policy_controller.hpp"
#include "host/act/safetensors.hpp"
#include "host/act/train.hpp"
#include "policy_impl.hpp"
#include "support/scratch.hpp"

namespace avaloha::act {
namespace {

namespace fs = std::filesystem;
using avaloha::testing::scratch;
using avaloha::testing::scratch_path;
using json = nlohmann::json;

ActConfig tiny(int cameras = 2) {
  ActConfig c;
  c.state_dim = 5;
  c.action_dim = 5;
  c.chunk_size = 8;
  c.n_action_steps = 8;
  c.dim_model = 32;
  c.n_heads = 4;
  c.dim_feedforward = 64;
  c.n_encoder_layers = 1;
  c.n_vae_encoder_layers = 1;
  c.backbone_width = 8;
  c.frozen_backbone_norm = false;
  c.image_height = 48;
  c.image_width = 64;
  c.dropout = 0.0;
  c.lr = c.lr_backbone = 1e-3;
  c.weight_decay = 0.0;
  for (int i = 0; i < cameras; ++i)
    c.cameras.push_back("cam" + std::to_string(i));
  return c;
}

NormStats stats_for(const ActConfig& c) {
  NormStats s = NormStats::imagenet_images(c.cameras);
  s.state_mean.assign(c.state_dim, 0.1f);
  s.state_std.assign(c.state_dim, 0.5f);
  s.action_mean.assign(c.action_dim, -0.2f);
  s.action_std.assign(c.action_dim, 2.0f);
  return s;
}

// A frame with a box whose place encodes `phase`, so the policy has something to look at.
std::vector<std::uint8_t> frame(int w, int h, double phase) {
  std::vector<std::uint8_t> rgb(static_cast<std::size_t>(w) * h * 3, 30);
  const int x0 = static_cast<int>((0.5 + 0.4 * std::sin(phase)) * (w - 12));
  for (int y = h / 3; y < h / 3 + 12; ++y)
    for (int x = x0; x < x0 + 12; ++x)
      for (int ch = 0; ch < 3; ++ch)
        rgb[(static_cast<std::size_t>(y) * w + x) * 3 + ch] =
            static_cast<std::uint8_t>(200 - 60 * ch);
  return rgb;
}

std::vector<float> predict(const ActPolicy& p, double phase) {
  const auto& c = p.config();
  std::vector<std::vector<std::uint8_t>> imgs;
  std::vector<hal::FrameView> views;
  for (std::size_t i = 0; i < c.cameras.size(); ++i)
    imgs.push_back(frame(c.image_width, c.image_height, phase + static_cast<double>(i)));
  for (auto& im : imgs)
    views.push_back({im.data(), c.image_width, c.image_height, 0, 0});
  std::vector<float> state(c.state_dim);
  for (int k = 0; k < c.state_dim; ++k)
    state[k] = static_cast<float>(std::sin(phase + k));
  return p.predict_chunk(state, views);
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(ActModel, LeRobotsDefaultHasItsParameterCountNamesAndShapes) {
  ActConfig c;  // LeRobot's defaults with chunk 100, one camera (act_lerobot_facts 1.8, 2.1)
  c.chunk_size = c.n_action_steps = 100;
  c.cameras = {"top"};
  detail::ActModel m(c);
  std::int64_t trainable = 0, frozen_floats = 0;
  for (const auto& p : m->parameters())
    if (p.requires_grad()) trainable += p.numel();
  const auto tensors = m->state_tensors();
  std::map<std::string, std::vector<std::int64_t>> shapes;
  for (const auto& [name, t] : tensors) {
    shapes[name] = t.sizes().vec();
    if (!t.requires_grad()) frozen_floats += t.numel();
  }
  EXPECT_EQ(trainable, 51'627'925);
  EXPECT_EQ(frozen_floats, 71'424) << "BN tensors and vae_encoder_pos_enc";
  EXPECT_EQ(tensors.size(), 234u);
  const std::map<std::string, std::vector<std::int64_t>> expect = {
      {"backbone.conv1.weight", {64, 3, 7, 7}},
      {"backbone.bn1.running_var", {64}},
      {"backbone.layer2.0.downsample.0.weight", {128, 64, 1, 1}},
      {"backbone.layer4.1.conv2.weight", {512, 512, 3, 3}},
      {"encoder.layers.3.self_attn.in_proj_weight", {1536, 512}},
      {"encoder.layers.0.linear1.weight", {3200, 512}},
      {"vae_encoder.layers.0.norm2.bias", {512}},
      {"decoder.layers.0.multihead_attn.out_proj.weight", {512, 512}},
      {"decoder.layers.0.norm3.weight", {512}},
      {"decoder.norm.weight", {512}},
      {"vae_encoder_cls_embed.weight", {1, 512}},
      {"vae_encoder_robot_state_input_proj.weight", {512, 21}},
      {"vae_encoder_action_input_proj.bias", {512}},
      {"vae_encoder_latent_output_proj.weight", {64, 512}},
      {"vae_encoder_pos_enc", {1, 102, 512}},
      {"encoder_robot_state_input_proj.weight", {512, 21}},
      {"encoder_latent_input_proj.weight", {512, 32}},
      {"encoder_img_feat_input_proj.weight", {512, 512, 1, 1}},
      {"encoder_1d_feature_pos_embed.weight", {2, 512}},
      {"decoder_pos_embed.weight", {100, 512}},
      {"action_head.weight", {21, 512}}};
  for (const auto& [name, shape] : expect) {
    ASSERT_TRUE(shapes.count(name)) << name;
    EXPECT_EQ(shapes[name], shape) << name;
  }
  EXPECT_FALSE(shapes.count("encoder.norm.weight")) << "Identity with post-norm";
  for (const auto& [name, _] : shapes)
    EXPECT_EQ(name.find("num_batches_tracked"), std::string::npos) << name;
}

TEST(ActModel, PositionEmbeddingsFollowLeRobotsRecipe) {
  const int d = 8, h = 3, w = 4;
  const auto p = detail::sinusoid_2d(d, h, w);
  ASSERT_EQ(p.sizes().vec(), (std::vector<std::int64_t>{1, d, h, w}));
  const auto a = p.accessor<float, 4>();
  const double two_pi = 2 * M_PI;
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j)
      for (int ch = 0; ch < d / 2; ++ch) {
        const double f = std::pow(10000.0, 2.0 * (ch / 2) / (d / 2));
        const double y = (i + 1) / (h + 1e-6) * two_pi / f, x = (j + 1) / (w + 1e-6) * two_pi / f;
        EXPECT_NEAR(a[0][ch][i][j], ch % 2 ? std::cos(y) : std::sin(y), 1e-5);
        EXPECT_NEAR(a[0][d / 2 + ch][i][j], ch % 2 ? std::cos(x) : std::sin(x), 1e-5);
      }
  const auto t = detail::sinusoid_1d(5, 6);
  EXPECT_NEAR(t[3][2].item<float>(), std::sin(3 / std::pow(10000.0, 2.0 / 6)), 1e-6);
  EXPECT_NEAR(t[3][5].item<float>(), std::cos(3 / std::pow(10000.0, 4.0 / 6)), 1e-6);
}

TEST(ActPolicy, SaveThenLoadGivesBitIdenticalChunksInLeRobotsLayout) {
  const auto c = tiny();
  const auto p = ActPolicy::create(c, stats_for(c), 7);
  const auto before = predict(p, 0.3);
  ASSERT_EQ(before.size(), static_cast<std::size_t>(c.chunk_size * c.action_dim));
  const auto dir = scratch("saveload");
  p.save(dir.string());
  for (const char* f :
       {"config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json",
        "policy_preprocessor_step_3_normalizer_processor.safetensors",
        "policy_postprocessor_step_0_unnormalizer_processor.safetensors"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  json cfg, extra;
  std::ifstream(dir / "config.json") >> cfg;
  std::ifstream(dir / "avaloha.json") >> extra;
  // The tiny preset's backbone is narrower than torchvision's: LeRobot must refuse it by name.
  EXPECT_EQ(cfg["type"], "avaloha_act");
  EXPECT_FALSE(extra["lerobot_loadable"].get<bool>());
  EXPECT_NE(extra["lerobot_incompatibility"].get<std::string>().find("width 8"), std::string::npos);
  EXPECT_EQ(cfg["input_features"]["observation.images.cam1"]["shape"], json::array({3, 48, 64}));
  EXPECT_EQ(cfg["output_features"]["action"]["shape"], json::array({5}));
  const auto model = SafetensorsFile::read((dir / "model.safetensors").string());
  EXPECT_NE(model.find("model.action_head.weight"), nullptr);
  const auto q = ActPolicy::load(dir.string());
  const auto after = predict(q, 0.3);
  ASSERT_EQ(after.size(), before.size());
  EXPECT_EQ(std::memcmp(after.data(), before.data(), after.size() * sizeof(float)), 0);
  EXPECT_EQ(q.stats().action_std, p.stats().action_std);
  EXPECT_NE(predict(q, 1.3), before) << "the output depends on the input";
}

TEST(ActPolicy, TheInferencePlanGivesTheTrainingModulesChunk) {
  // Folded batch norm, one backbone batch, the constant tokens and decoder queries computed once:
  // the same chunk as the module's forward, for the layouts a checkpoint can ask for.
  struct Case {
    const char* name;
    int cameras, width, decoder_layers;
    bool frozen, pre_norm;
    const char* activation;
  };
  for (const Case k : {Case{"learned norm, 2 cameras", 2, 8, 1, false, false, "relu"},
                       Case{"frozen norm, 1 camera", 1, 16, 1, true, false, "relu"},
                       Case{"pre-norm, 3 cameras, gelu", 3, 8, 1, false, true, "gelu"},
                       Case{"two decoder layers", 2, 8, 2, false, false, "relu"}}) {
    auto c = tiny(k.cameras);
    c.backbone_width = k.width;
    c.frozen_backbone_norm = k.frozen;
    c.pre_norm = k.pre_norm;
    c.n_decoder_layers = k.decoder_layers;
    c.feedforward_activation = k.activation;
    auto p = ActPolicy::create(c, stats_for(c), 11);
    {  // batch norm statistics away from (0, 1), so folding them is exercised
      torch::NoGradGuard no_grad;
      for (auto& [name, t] : p.impl().model->state_tensors())
        if (name.find("running_var") != std::string::npos)
          t.uniform_(0.5, 1.5);
        else if (name.find("running_mean") != std::string::npos)
          t.uniform_(-0.2, 0.2);
    }
    p.set_inference_plan(false);
    const auto module = predict(p, 0.4);
    p.set_inference_plan(true);
    const auto planned = predict(p, 0.4);
    ASSERT_EQ(planned.size(), module.size()) << k.name;
    double worst = 0;
    for (std::size_t i = 0; i < module.size(); ++i)
      worst = std::max(worst, static_cast<double>(std::fabs(planned[i] - module[i])));
    EXPECT_LT(worst, 1e-5) << k.name;
    EXPECT_NE(predict(p, 1.4), planned) << k.name << ": the plan's output depends on the input";
    EXPECT_EQ(predict(p, 0.4), planned) << k.name << ": the plan is deterministic";
  }
}

TEST(ActPolicy, LeRobotsOlderLayoutWithStatisticsInsideTheModelLoadsTheSame) {
  // A LeRobot checkpoint has no avaloha.json: torchvision's width 64 and frozen batch norm.
  auto c = tiny(1);
  c.backbone_width = 64;
  c.frozen_backbone_norm = true;
  const auto p = ActPolicy::create(c, stats_for(c), 3);
  const auto dir = scratch("oldlayout");
  p.save(dir.string());
  // LeRobot <= 0.3: normalize_inputs / normalize_targets / unnormalize_outputs buffers inside
  // model.safetensors, no processor files.
  const auto model = SafetensorsFile::read((dir / "model.safetensors").string());
  std::vector<TensorToWrite> all;
  for (const auto& t : model.tensors())
    all.push_back({t.name, t.shape, model.floats(t)});
  const auto& s = p.stats();
  auto add = [&](const std::string& n, const std::vector<float>& v, std::vector<std::int64_t> sh) {
    all.push_back({n, std::move(sh), v});
  };
  add("normalize_inputs.buffer_observation_state.mean", s.state_mean, {5});
  add("normalize_inputs.buffer_observation_state.std", s.state_std, {5});
  add("normalize_inputs.buffer_observation_images_cam0.mean",
      {s.image_mean.at("cam0").begin(), s.image_mean.at("cam0").end()}, {3, 1, 1});
  add("normalize_inputs.buffer_observation_images_cam0.std",
      {s.image_std.at("cam0").begin(), s.image_std.at("cam0").end()}, {3, 1, 1});
  add("normalize_targets.buffer_action.mean", s.action_mean, {5});
  add("normalize_targets.buffer_action.std", s.action_std, {5});
  add("unnormalize_outputs.buffer_action.mean", s.action_mean, {5});
  add("unnormalize_outputs.buffer_action.std", s.action_std, {5});
  write_safetensors((dir / "model.safetensors").string(), all);
  for (const char* f : {"policy_preprocessor_step_3_normalizer_processor.safetensors",
                        "policy_postprocessor_step_0_unnormalizer_processor.safetensors",
                        "policy_preprocessor.json", "policy_postprocessor.json", "avaloha.json"})
    fs::remove(dir / f);
  const auto q = ActPolicy::load(dir.string());
  EXPECT_EQ(q.stats().state_std, s.state_std);
  EXPECT_EQ(q.stats().action_mean, s.action_mean);
  EXPECT_TRUE(q.config().frozen_backbone_norm);
  EXPECT_EQ(q.config().backbone_width, 64);
  EXPECT_EQ(predict(q, 0.7), predict(p, 0.7));
}

TEST(ActPolicy, MismatchesAndBadInputsAreNamed) {
  const auto c = tiny(1);
  const auto p = ActPolicy::create(c, stats_for(c), 1);
  const auto dir = scratch("mismatch");
  p.save(dir.string());
  // A config that builds other shapes than the file holds.
  json cfg;
  std::ifstream(dir / "config.json") >> cfg;
  cfg["dim_feedforward"] = 48;
  std::ofstream(dir / "config.json") << cfg.dump();
  auto e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("model.vae_encoder.layers.0.linear1.weight is [64, 32] in the file, the model "
                   "needs [48, 32]"),
            std::string::npos)
      << e;
  cfg["dim_feedforward"] = 64;
  std::ofstream(dir / "config.json") << cfg.dump();
  // A tensor missing, then one too many.
  const auto model = SafetensorsFile::read((dir / "model.safetensors").string());
  std::vector<TensorToWrite> all;
  for (const auto& t : model.tensors())
    if (t.name != "model.action_head.bias") all.push_back({t.name, t.shape, model.floats(t)});
  write_safetensors((dir / "model.safetensors").string(), all);
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("missing tensor model.action_head.bias [5]"), std::string::npos) << e;
  all.push_back({"model.action_head.bias", {5}, std::vector<float>(5, 0)});
  all.push_back({"model.is_pad_head.weight", {1, 32}, std::vector<float>(32, 0)});
  write_safetensors((dir / "model.safetensors").string(), all);
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("unexpected tensor model.is_pad_head.weight"), std::string::npos) << e;
  // Statistics missing.
  all.pop_back();
  write_safetensors((dir / "model.safetensors").string(), all);
  const auto norm = dir / "policy_preprocessor_step_3_normalizer_processor.safetensors";
  write_safetensors(norm.string(), {{"action.mean", {5}, std::vector<float>(5, 0)}});
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("missing normalisation statistics observation.state.mean"), std::string::npos)
      << e;
  EXPECT_NE(error_of([&] { ActPolicy::load((dir / "nothing").string()); }).find("config.json"),
            std::string::npos);
  // A NaN weight (a diverged run) is refused by name, never run.
  for (auto& t : all)
    if (t.name == "model.action_head.bias") t.values[2] = std::nanf("");
  write_safetensors((dir / "model.safetensors").string(), all);
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("tensor model.action_head.bias holds NaN or infinite values"), std::string::npos)
      << e;
  // Our own settings file: damaged, or a field of the wrong type, named with the file and key.
  std::ofstream(dir / "avaloha.json") << "{\"backbone_width\": ";
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("avaloha.json is not valid JSON: parse error"), std::string::npos) << e;
  std::ofstream(dir / "avaloha.json") << R"({"backbone_width": "wide"})";
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(
      e.find("avaloha.json: 'backbone_width' must be a whole number in 1..4096 (got \"wide\")"),
      std::string::npos)
      << e;
  std::ofstream(dir / "avaloha.json") << R"({"frozen_backbone_norm": 1})";
  e = error_of([&] { ActPolicy::load(dir.string()); });
  EXPECT_NE(e.find("'frozen_backbone_norm' must be true or false"), std::string::npos) << e;
  std::ofstream(dir / "a_file") << "not a folder";
  EXPECT_NE(error_of([&] {
              ActPolicy::load((dir / "a_file").string());
            }).find("is not a checkpoint folder"),
            std::string::npos);
  // Inputs that do not fit the policy.
  std::vector<std::uint8_t> img(48 * 64 * 3);
  std::vector<hal::FrameView> one = {{img.data(), 64, 48, 0, 0}};
  std::vector<float> state14(14), state5(5);
  EXPECT_NE(error_of([&] {
              p.predict_chunk(state14, one);
            }).find("the state has 14 values, the policy was trained on 5"),
            std::string::npos);
  EXPECT_NE(error_of([&] { p.predict_chunk(state5, {}); }).find("0 frames for 1 cameras"),
            std::string::npos);
  std::vector<hal::FrameView> small = {{img.data(), 32, 24, 0, 0}};
  EXPECT_NE(error_of([&] {
              p.predict_chunk(state5, small);
            }).find("camera cam0 gives 32x24, the policy takes 64x48"),
            std::string::npos);
  // Config checks.
  auto bad = c;
  bad.temporal_ensemble_coeff = 0.01;
  EXPECT_NE(error_of([&] { bad.validate(); }).find("n_action_steps = 1"), std::string::npos);
  bad = c;
  bad.dim_model = 30;
  EXPECT_NE(error_of([&] { bad.validate(); }).find("multiple of n_heads"), std::string::npos);
  auto st = stats_for(c);
  st.state_std.pop_back();
  EXPECT_NE(error_of([&] { ActPolicy::create(c, st, 0); }).find("observation.state.std has 4"),
            std::string::npos);
}

TEST(ActPolicy, CameraConfigurationsAreThePapers) {
  EXPECT_EQ(cameras_of_configuration("AV"),
            (std::vector<std::string>{"zed_cam_left", "zed_cam_right"}));
  EXPECT_EQ(cameras_of_configuration("AV+Static+Wrist").size(), 6u);
  EXPECT_EQ(cameras_of_configuration("Static+Wrist"),
            (std::vector<std::string>{"overhead_cam", "worms_eye_cam", "wrist_cam_left",
                                      "wrist_cam_right"}));
  EXPECT_TRUE(configuration_uses_av("AV+Wrist"));
  EXPECT_FALSE(configuration_uses_av("Wrist"));
  EXPECT_NE(error_of([] { cameras_of_configuration("Zed"); }).find("AV, AV+Static"),
            std::string::npos);
}

Dataset synthetic(const ActConfig& c, int episodes, int length) {
  Dataset d;
  d.cameras = c.cameras;
  d.height = c.image_height;
  d.width = c.image_width;
  d.state_dim = c.state_dim;
  d.action_dim = c.action_dim;
  for (int e = 0; e < episodes; ++e) {
    Episode ep;
    ep.length = length;
    for (int t = 0; t < length; ++t) {
      const double phase = 0.15 * t + e;
      for (int k = 0; k < c.state_dim; ++k) {
        ep.state.push_back(static_cast<float>(std::sin(phase + k)));
        ep.action.push_back(static_cast<float>(std::sin(phase + 0.15 + k)));
      }
    }
    for (std::size_t cam = 0; cam < c.cameras.size(); ++cam) {
      std::vector<std::uint8_t> frames;
      for (int t = 0; t < length; ++t) {
        const auto f =
            frame(c.image_width, c.image_height, 0.15 * t + e + static_cast<double>(cam));
        frames.insert(frames.end(), f.begin(), f.end());
      }
      ep.frames.push_back(std::move(frames));
    }
    d.episodes.push_back(std::move(ep));
  }
  return d;
}

TEST(ActTrain, StatisticsComeFromTheDataAndAConstantJointGetsTheFloor) {
  auto c = tiny(1);
  auto d = synthetic(c, 2, 20);
  for (auto& e : d.episodes)
    for (std::int64_t t = 0; t < e.length; ++t)
      e.state[static_cast<std::size_t>(t) * c.state_dim + 2] = 0.7f;  // never moves
  const auto s = compute_stats(d);
  EXPECT_FLOAT_EQ(s.state_mean[2], 0.7f);
  EXPECT_FLOAT_EQ(s.state_std[2], 0.01f) << "clipped, as the original ACT does";
  EXPECT_GT(s.state_std[0], 0.3f);
  EXPECT_FLOAT_EQ(s.image_std.at("cam0")[0], 0.229f);
}

TEST(ActTrain, ATinyConfigurationOverfitsOneEpisode) {
  const auto c = tiny(1);
  auto data = synthetic(c, 1, 40);
  auto policy = ActPolicy::create(c, compute_stats(data), 11);
  TrainOptions o;
  o.steps = 300;
  o.batch = 8;
  o.log_every = 50;
  o.checkpoint_every = 0;
  // One thread: OpenMP workers that spin at barriers slow 20x on a busy machine (98-120 s
  // beside two CPU-bound processes with 2 threads; 5 s idle).
  o.threads = 1;
  o.out = scratch("overfit").string();
  std::vector<double> l1s;
  const auto r = train(policy, data, o, [&](const TrainProgress& p) { l1s.push_back(p.l1); });
  ASSERT_EQ(l1s.size(), 6u);
  // Normalised L1: the actions' spread is ~0.7 of a std, so 0.1 is a 7x reduction from the start.
  EXPECT_LT(r.l1, 0.1) << "first window " << l1s.front();
  EXPECT_GT(l1s.front(), 2 * r.l1);
  EXPECT_FALSE(r.checkpoint.empty());
  // The trained policy predicts the episode's next actions from its frames and state.
  const auto& e = data.episodes[0];
  const int t = 17;
  std::vector<hal::FrameView> views = {
      {e.frames[0].data() + static_cast<std::size_t>(t) * 48 * 64 * 3, 64, 48, 0, 0}};
  const auto chunk = policy.predict_chunk(
      std::span<const float>(e.state).subspan(static_cast<std::size_t>(t) * 5, 5), views);
  double err = 0;
  for (int k = 0; k < c.chunk_size; ++k)
    for (int j = 0; j < 5; ++j)
      err += std::fabs(chunk[k * 5 + j] - e.action[static_cast<std::size_t>(t + k) * 5 + j]);
  EXPECT_LT(err / (c.chunk_size * 5), 0.15) << "mean absolute action error, raw units";
}

// Trains a few steps on `data` from the same start and stats; returns the L1 and a prediction.
std::pair<double, std::vector<float>> short_run(const ActConfig& c, const Dataset& data,
                                                const NormStats& stats, Labels labels,
                                                const std::string& name) {
  auto policy = ActPolicy::create(c, stats, 5);
  TrainOptions o;
  o.steps = 6;
  o.batch = 4;
  o.log_every = 6;
  o.checkpoint_every = 0;
  o.threads = 1;
  o.labels = labels;
  o.policy_weight = 0.25;
  o.out = scratch(name).string();
  const auto r = train(policy, data, o);
  return {r.l1, predict(policy, 0.4)};
}

TEST(ActTrain, UnderOperatorLabelsThePolicysOwnTicksTeachNothingAndUnderAllTheyDo) {
  const auto c = tiny(1);
  auto data = synthetic(c, 2, 30);
  // Episode 1 is a DAgger episode: the demonstrator commanded ticks 10-19, the policy the rest.
  data.episodes[1].intervention.assign(30, 0);
  for (int t = 10; t < 20; ++t)
    data.episodes[1].intervention[static_cast<std::size_t>(t)] = 1;
  const auto stats = compute_stats(data);
  // The same data but for the policy's own actions, scrambled.
  auto other = data;
  for (std::int64_t t = 0; t < 30; ++t)
    if (!data.episodes[1].intervention[static_cast<std::size_t>(t)])
      for (int j = 0; j < c.action_dim; ++j)
        other.episodes[1].action[static_cast<std::size_t>(t * c.action_dim + j)] *= -3.0f;
  const auto a = short_run(c, data, stats, Labels::kOperator, "labels_a");
  const auto b = short_run(c, other, stats, Labels::kOperator, "labels_b");
  EXPECT_EQ(a.first, b.first) << "the policy's actions are no targets";
  EXPECT_EQ(a.second, b.second);
  const auto all_a = short_run(c, data, stats, Labels::kAll, "labels_all_a");
  const auto all_b = short_run(c, other, stats, Labels::kAll, "labels_all_b");
  EXPECT_NE(all_a.first, all_b.first) << "every tick is a target";
  const auto w_a = short_run(c, data, stats, Labels::kWeighted, "labels_w_a");
  const auto w_b = short_run(c, other, stats, Labels::kWeighted, "labels_w_b");
  EXPECT_NE(w_a.first, w_b.first) << "weighted, not ignored";
  // A dataset whose only episode the policy drove alone has nothing to learn under kOperator.
  Dataset alone = data;
  alone.episodes.erase(alone.episodes.begin());
  alone.episodes[0].intervention.assign(30, 0);
  const auto why = error_of([&] { short_run(c, alone, stats, Labels::kOperator, "labels_none"); });
  EXPECT_NE(why.find("--labels all"), std::string::npos) << why;
}

TEST(ActTrain, AResumedRunContinuesTheSameSequence) {
  auto c = tiny(1);
  c.dropout = 0.1;  // the draws of dropout and the VAE must resume too
  const auto data = synthetic(c, 2, 16);
  const auto stats = compute_stats(data);
  TrainOptions o;
  o.batch = 4;
  o.log_every = 5;
  o.seed = 5;
  o.steps = 12;
  o.checkpoint_every = 6;
  o.out = scratch("straight").string();
  auto a = ActPolicy::create(c, stats, 2);
  train(a, data, o);
  // The same run stopped at 6 (a checkpoint) and resumed to 12.
  o.out = scratch("resumed").string();
  auto b = ActPolicy::create(c, stats, 2);
  o.steps = 6;
  train(b, data, o);
  EXPECT_EQ(fs::path(last_checkpoint(o.out)).parent_path().filename(), "000006");
  o.steps = 12;
  o.resume = true;
  auto fresh = ActPolicy::create(c, stats, 99);  // replaced by the checkpoint
  const auto r = train(fresh, data, o);
  EXPECT_EQ(r.first_step, 6);
  EXPECT_EQ(r.last_step, 12);
  const auto pa = predict(a, 0.4), pb = predict(fresh, 0.4);
  for (std::size_t i = 0; i < pa.size(); ++i)
    EXPECT_NEAR(pa[i], pb[i], 1e-5) << i;
}

}  // namespace
}  // namespace avaloha::act

namespace avaloha::act {
namespace {

struct FakeTick {
  std::vector<hal::JointState> arms;
  std::vector<std::vector<std::uint8_t>> images;
  std::vector<hal::FrameView> frames;
  host::TickInput input(std::int64_t tick) {
    host::TickInput in;
    in.tick = tick;
    in.arms = arms;
    in.frames = frames;
    return in;
  }
};

FakeTick fake_robot(const ActConfig& c, int frame_w, int frame_h) {
  FakeTick f;
  f.arms.resize(1);
  f.arms[0].count = c.state_dim;
  for (int k = 0; k < c.state_dim; ++k)
    f.arms[0].position[k] = 0.1 * k;
  f.images.push_back(frame(frame_w, frame_h, 0.2));
  f.frames.push_back({f.images[0].data(), frame_w, frame_h, 0, 0});
  return f;
}

std::vector<float> expected_chunk(const ActPolicy& p, const FakeTick& f) {
  std::vector<float> state(p.config().state_dim);
  for (int k = 0; k < p.config().state_dim; ++k)
    state[k] = static_cast<float>(f.arms[0].position[k]);
  // The controller resizes the frame to the policy's size first.
  std::vector<std::uint8_t> img(static_cast<std::size_t>(p.config().image_width) *
                                p.config().image_height * 3);
  resize_rgb(f.frames[0].rgb, f.frames[0].width, f.frames[0].height, img.data(),
             p.config().image_width, p.config().image_height);
  std::vector<hal::FrameView> v = {
      {img.data(), p.config().image_width, p.config().image_height, 0, 0}};
  return p.predict_chunk(state, v);
}

TEST(PolicyController, PlaysNActionStepsPerInferenceFromFramesOfAnySize) {
  auto c = tiny(1);
  c.n_action_steps = 3;
  const auto p = ActPolicy::create(c, stats_for(c), 4);
  auto robot = fake_robot(c, 128, 96);  // rendered at twice the policy's size
  PolicyController ctl(p, {"cam0"}, {5});
  const auto chunk = expected_chunk(p, robot);
  ctl.start(robot.input(0));
  for (std::int64_t t = 0; t < 7; ++t) {
    host::Command cmd;
    ASSERT_TRUE(ctl.decide(robot.input(t), cmd)) << t;
    ASSERT_TRUE(cmd.valid[0]);
    const auto row = t % 3;  // a new chunk at ticks 0, 3, 6 (the observation does not change)
    for (int j = 0; j < 5; ++j)
      EXPECT_FLOAT_EQ(static_cast<float>(cmd.q[0][j]), chunk[row * 5 + j]) << t;
  }
  EXPECT_EQ(ctl.counters().inferences, 3);
  EXPECT_EQ(ctl.counters().late_chunks, 0);
}

TEST(PolicyController, ALateChunkHoldsThenStartsAtTheRowOfTheCurrentTick) {
  const auto c = tiny(1);
  const auto p = ActPolicy::create(c, stats_for(c), 5);
  auto robot = fake_robot(c, 64, 48);
  // The test holds the inference thread until the first tick has gone by, then waits for it to
  // finish: no assumption about how long an inference takes on a busy machine.
  std::promise<void> release, done;
  std::shared_future<void> released = release.get_future().share();
  PolicyControllerOptions o;
  o.wait_ns = 0;  // hardware-like: never wait
  o.before_inference = [released] { released.wait(); };
  o.after_inference = [&done, first = true]() mutable {
    if (first) done.set_value();
    first = false;
  };
  PolicyController ctl(p, {"cam0"}, {5}, o);
  const auto chunk = expected_chunk(p, robot);
  host::Command cmd;
  EXPECT_FALSE(ctl.decide(robot.input(0), cmd)) << "the chunk cannot be in yet";
  EXPECT_EQ(ctl.counters().late_chunks, 1);
  release.set_value();
  done.get_future().wait();
  ASSERT_TRUE(ctl.decide(robot.input(3), cmd));
  EXPECT_EQ(ctl.counters().stale_skipped, 3) << "rows for ticks 0..2 have passed";
  for (int j = 0; j < 5; ++j)
    EXPECT_FLOAT_EQ(static_cast<float>(cmd.q[0][j]), chunk[3 * 5 + j]);
}

TEST(PolicyController, TemporalEnsemblingInfersEveryTickAndAveragesAsTheEnsembler) {
  auto c = tiny(1);
  c.n_action_steps = 1;
  c.temporal_ensemble_coeff = 0.01;
  const auto p = ActPolicy::create(c, stats_for(c), 6);
  auto robot = fake_robot(c, 64, 48);
  PolicyController ctl(p, {"cam0"}, {5});
  TemporalEnsembler reference(0.01, c.chunk_size, 5);
  const auto chunk = expected_chunk(p, robot);
  std::vector<float> want(5);
  for (std::int64_t t = 0; t < 4; ++t) {
    host::Command cmd;
    ASSERT_TRUE(ctl.decide(robot.input(t), cmd));
    reference.update(chunk, want);
    for (int j = 0; j < 5; ++j)
      EXPECT_NEAR(cmd.q[0][j], want[j], 1e-6);
  }
  EXPECT_EQ(ctl.counters().inferences, 4);
}

TEST(PolicyController, AHandBackDropsTheQueueAndTheNextActionComesFromTheCurrentObservation) {
  auto c = tiny(1);
  c.n_action_steps = 5;
  const auto p = ActPolicy::create(c, stats_for(c), 7);
  auto robot = fake_robot(c, 64, 48);
  PolicyController ctl(p, {"cam0"}, {5});
  const auto first = expected_chunk(p, robot);
  ctl.start(robot.input(0));
  host::Command cmd;
  ASSERT_TRUE(ctl.decide(robot.input(0), cmd));
  ASSERT_TRUE(ctl.decide(robot.input(1), cmd));
  for (int j = 0; j < 5; ++j)
    EXPECT_FLOAT_EQ(static_cast<float>(cmd.q[0][j]), first[5 + j]);
  // The operator took the arm elsewhere; it is handed back at tick 2.
  for (int k = 0; k < 5; ++k)
    robot.arms[0].position[k] = -0.3 + 0.05 * k;
  const auto second = expected_chunk(p, robot);
  ctl.resume(robot.input(2));
  ASSERT_TRUE(ctl.decide(robot.input(2), cmd));
  for (int j = 0; j < 5; ++j)
    EXPECT_FLOAT_EQ(static_cast<float>(cmd.q[0][j]), second[j]) << "row 0 of a chunk from now";
  EXPECT_NE(first[10], second[0]) << "the queue would have played another action";
  EXPECT_EQ(ctl.counters().inferences, 2);
  EXPECT_EQ(ctl.counters().resumes, 1);
}

TEST(PolicyController, AChunkInFlightAcrossAHandBackIsNotPlayed) {
  const auto c = tiny(1);
  const auto p = ActPolicy::create(c, stats_for(c), 8);
  auto robot = fake_robot(c, 64, 48);
  // Each inference waits for its own release; the test waits for each to end: no assumption
  // about how long one takes.
  std::promise<void> release[2], done[2];
  std::shared_future<void> released[2] = {release[0].get_future().share(),
                                          release[1].get_future().share()};
  int started = 0, ended = 0;
  PolicyControllerOptions o;
  o.wait_ns = 0;  // hardware-like: never wait
  o.before_inference = [&] { released[std::min(started++, 1)].wait(); };
  o.after_inference = [&] {
    if (ended < 2) done[ended].set_value();
    ++ended;
  };
  PolicyController ctl(p, {"cam0"}, {5}, o);
  host::Command cmd;
  EXPECT_FALSE(ctl.decide(robot.input(0), cmd)) << "asked at tick 0, not in yet";
  for (int k = 0; k < 5; ++k)
    robot.arms[0].position[k] = 0.4 - 0.1 * k;  // the operator moved the arm meanwhile
  const auto now = expected_chunk(p, robot);
  ctl.resume(robot.input(1));
  release[0].set_value();
  done[0].get_future().wait();
  EXPECT_FALSE(ctl.decide(robot.input(1), cmd)) << "tick 0's chunk dropped, tick 1's asked";
  EXPECT_EQ(ctl.counters().dropped_chunks, 1);
  release[1].set_value();
  done[1].get_future().wait();
  ASSERT_TRUE(ctl.decide(robot.input(2), cmd));
  for (int j = 0; j < 5; ++j)
    EXPECT_FLOAT_EQ(static_cast<float>(cmd.q[0][j]), now[5 + j]) << "tick 1's chunk, at tick 2";
}

TEST(PolicyController, ARobotThatDoesNotFitThePolicyIsNamed) {
  const auto c = tiny(1);
  const auto p = ActPolicy::create(c, stats_for(c), 7);
  EXPECT_NE(error_of([&] {
              PolicyController(p, {"overhead_cam"}, {5});
            }).find("needs camera cam0, the robot has: overhead_cam"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              PolicyController(p, {"cam0"}, {7, 7});
            }).find("the robot has 14 joints, the policy takes 5"),
            std::string::npos);
}

}  // namespace
}  // namespace avaloha::act

namespace avaloha::act {
namespace {

TEST(ActPresets, ThePresetsAreLeRobotsModelAndTwoSmallerOnesAndABadNameIsRefused) {
  const ActConfig lerobot = preset("lerobot"), small = preset("small"), tiny = preset("tiny"),
                  compact = preset("compact");
  EXPECT_EQ(compact.dim_model, small.dim_model);
  EXPECT_EQ(compact.backbone_width, 64) << "compact is what LeRobot's config can express";
  // Which of them LeRobot can build: the ones with torchvision's ResNet-18.
  for (const char* name : {"lerobot", "compact", "small", "tiny"}) {
    auto c = preset(name);
    c.cameras = {"cam0"};
    c.image_height = 64;
    c.image_width = 64;
    const auto p = ActPolicy::create(c, stats_for(c), 0);
    EXPECT_EQ(p.lerobot_incompatibility().empty(), c.backbone_width == 64) << name;
  }
  EXPECT_EQ(lerobot.dim_model, ActConfig{}.dim_model);
  EXPECT_TRUE(lerobot.frozen_backbone_norm) << "LeRobot's model keeps ImageNet batch norm frozen";
  EXPECT_EQ(small.dim_model, 256);
  EXPECT_FALSE(small.frozen_backbone_norm);
  EXPECT_LT(tiny.dim_model, small.dim_model);
  try {
    preset("huge");
    FAIL() << "an unknown preset was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'huge': use lerobot"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace avaloha::act
