// Checkpoints between our C++ and an independent PyTorch eager implementation of LeRobot's ACT
// (tests/integration/act_reference.py, python3-torch) that loads them the way LeRobot does
// (config.json "type": "act", torchvision's ResNet-18, the statistics through the two pipeline
// JSONs): ours into it, one in LeRobot's layout out of it, and back; the same chunk each way.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "host/act/policy.hpp"
#include "host/act/safetensors.hpp"
#include "support/scratch.hpp"

namespace avaloha::act {
namespace {

namespace fs = std::filesystem;
using avaloha::testing::scratch;
using avaloha::testing::scratch_path;
using json = nlohmann::json;

std::string python(const std::string& args) {
  std::string out;
  FILE* f = popen(
      ("/usr/bin/python3 " + std::string(AVALOHA_ACT_REFERENCE) + " " + args + " 2>&1").c_str(),
      "r");
  if (!f) return out;
  char buf[4096];
  while (fgets(buf, sizeof buf, f))
    out += buf;
  pclose(f);
  return out;
}

json parse_or_fail(const std::string& out) {
  try {
    return json::parse(out);
  } catch (const std::exception&) {
    ADD_FAILURE() << "act_reference.py: " << out;
    return json();
  }
}

// The inputs act_reference.py builds: state sin(0.3 + k), pixel (7x + 13y + 50c + 30cam) % 256.
struct Inputs {
  std::vector<float> state;
  std::vector<std::vector<std::uint8_t>> images;
  std::vector<hal::FrameView> frames;
};
Inputs fixed_inputs(const ActConfig& c) {
  Inputs in;
  for (int k = 0; k < c.state_dim; ++k)
    in.state.push_back(static_cast<float>(std::sin(0.3 + k)));
  const int h = c.image_height, w = c.image_width;
  in.images.resize(c.cameras.size());
  for (std::size_t cam = 0; cam < c.cameras.size(); ++cam) {
    auto& im = in.images[cam];
    im.resize(static_cast<std::size_t>(h) * w * 3);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        for (int ch = 0; ch < 3; ++ch)
          im[(static_cast<std::size_t>(y) * w + x) * 3 + ch] = static_cast<std::uint8_t>(
              (x * 7 + y * 13 + ch * 50 + static_cast<int>(cam) * 30) % 256);
    in.frames.push_back({im.data(), w, h, 0, 0});
  }
  return in;
}

double worst_difference(const json& theirs, const std::vector<float>& ours) {
  EXPECT_EQ(theirs.size(), ours.size());
  if (!theirs.is_array() || theirs.size() != ours.size()) return 1e9;
  double worst = 0;
  for (std::size_t i = 0; i < ours.size(); ++i)
    worst = std::max(worst, std::fabs(theirs[i].get<double>() - ours[i]));
  return worst;
}

ActConfig small_config(int width, bool frozen) {
  ActConfig c;
  c.state_dim = c.action_dim = 21;
  c.chunk_size = c.n_action_steps = 10;
  c.dim_model = 64;
  c.n_heads = 4;
  c.dim_feedforward = 128;
  c.n_encoder_layers = 2;
  c.n_vae_encoder_layers = 1;
  c.backbone_width = width;
  c.frozen_backbone_norm = frozen;
  c.cameras = {"cam0", "cam1"};
  c.image_height = 64;
  c.image_width = 96;
  return c;
}

NormStats stats_of(const ActConfig& c) {
  NormStats s = NormStats::imagenet_images(c.cameras);
  for (int k = 0; k < c.state_dim; ++k) {
    s.state_mean.push_back(0.05f * k);
    s.state_std.push_back(0.5f + 0.01f * k);
    s.action_mean.push_back(-0.02f * k);
    s.action_std.push_back(1.5f);
  }
  s.image_mean["cam1"] = {0.5f, 0.4f, 0.3f};  // not ImageNet: the stats must travel too
  return s;
}

struct Backbone {
  int width;
  bool frozen;
  const char* name;
};
void PrintTo(const Backbone& b, std::ostream* os) {
  *os << b.name;
}
class ActReference : public ::testing::TestWithParam<Backbone> {};

TEST_P(ActReference, PyTorchEagerReadsOurCheckpointAndPredictsTheSameChunk) {
  const auto b = GetParam();
  const bool lerobot_backbone = b.width == 64;
  const auto c = small_config(b.width, b.frozen);
  // Saved and loaded first: the chunk compared is the loaded checkpoint's.
  auto policy = ActPolicy::create(c, stats_of(c), 21);
  const auto dir = scratch_path(std::string("ours_") + b.name);
  policy.save(dir.string());
  policy = ActPolicy::load(dir.string());
  auto in = fixed_inputs(c);
  const auto ours = policy.predict_chunk(in.state, in.frames);
  if (lerobot_backbone) {
    // Loaded the way LeRobot loads it: nothing but config.json, the model and the pipelines
    // (learned batch norm is read as LeRobot's FrozenBatchNorm2d buffers).
    const auto theirs = parse_or_fail(python("predict " + dir.string()));
    EXPECT_LT(worst_difference(theirs, ours), 1e-5);
  } else {
    // A width LeRobot cannot build: refused by name, not by ~100 shape mismatches.
    const auto refused = parse_or_fail(python("predict " + dir.string()));
    EXPECT_NE(refused.value("refused", std::string()).find("avaloha_act"), std::string::npos)
        << refused.dump();
    // The same maths when the width is given.
    const auto theirs = parse_or_fail(python("predict --avaloha " + dir.string()));
    EXPECT_LT(worst_difference(theirs, ours), 1e-5);
  }
}

INSTANTIATE_TEST_SUITE_P(Backbones, ActReference,
                         ::testing::Values(Backbone{16, false, "narrow_learned_bn"},
                                           Backbone{64, true, "torchvision_frozen_bn"},
                                           Backbone{64, false, "compact_learned_bn"}),
                         [](const auto& param_info) { return param_info.param.name; });

TEST(ActReferenceLeRobotLayout, ACheckpointInLeRobotsLayoutLoadsGivesItsChunkAndGoesBackWhole) {
  // The reference writes what LeRobot writes, with each thing a loader can get wrong: an int for
  // replace_final_stride_with_dilation, the single camera as observation.image, the normaliser at
  // step 4 (its file named only in policy_preprocessor.json), pre- and postprocessor action means
  // 0.05 apart, count statistics stored as I64, quantiles.
  const auto dir = scratch_path("theirs");
  const auto written = parse_or_fail(python("write-lerobot " + dir.string() + " 3"));
  ASSERT_TRUE(written.contains("written")) << written.dump();
  const auto theirs = parse_or_fail(python("predict " + dir.string()));
  auto policy = ActPolicy::load(dir.string());
  const auto& c = policy.config();
  ASSERT_EQ(c.cameras, std::vector<std::string>{"observation.image"});
  EXPECT_EQ(c.state_dim, 14);
  const auto pre = SafetensorsFile::read(
      (dir / "policy_preprocessor_step_4_normalizer_processor.safetensors").string());
  const auto pre_action_mean = pre.floats(*pre.find("action.mean"));
  for (int k = 0; k < c.action_dim; ++k)  // LeRobot unnormalises with the postprocessor's
    EXPECT_NEAR(policy.stats().action_mean[k], pre_action_mean[k] + 0.05f, 1e-6);
  ASSERT_TRUE(policy.stats().extra.count("observation.state.count"));
  EXPECT_EQ(policy.stats().extra.at("observation.state.count").values, std::vector<float>{1234.0f});
  auto in = fixed_inputs(c);
  const auto planned = policy.predict_chunk(in.state, in.frames);
  EXPECT_LT(worst_difference(theirs, planned), 1e-5);
  policy.set_inference_plan(false);
  EXPECT_LT(worst_difference(theirs, policy.predict_chunk(in.state, in.frames)), 1e-5);

  // Written back by us: LeRobot's way of loading gives the same chunk, and every statistic it
  // was given is still there.
  const auto back = scratch_path("theirs_back");
  policy.save(back.string());
  EXPECT_LT(worst_difference(parse_or_fail(python("predict " + back.string())), planned), 1e-5);
  json pipeline;
  std::ifstream(back / "policy_preprocessor.json") >> pipeline;
  const auto state_file = pipeline["steps"].back()["state_file"].get<std::string>();
  const auto again = SafetensorsFile::read((back / state_file).string());
  for (const char* name : {"observation.state.min", "observation.state.q99", "action.max",
                           "observation.image.count", "observation.image.mean"})
    EXPECT_NE(again.find(name), nullptr) << name;
}

}  // namespace
}  // namespace avaloha::act
