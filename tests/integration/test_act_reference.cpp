// A checkpoint our C++ writes, read by an independent PyTorch eager implementation of LeRobot's
// ACT (tests/integration/act_reference.py, python3-torch): the same chunk for the same inputs, with
// a backbone trained from scratch (learned batch norm) and with torchvision's frozen one.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "host/act/policy.hpp"
#include "support/run_cli.hpp"

namespace avaloha::act {
namespace {

namespace fs = std::filesystem;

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

class ActReference : public ::testing::TestWithParam<bool> {};

TEST_P(ActReference, PyTorchEagerReadsOurCheckpointAndPredictsTheSameChunk) {
  const bool lerobot_backbone = GetParam();
  ActConfig c;
  c.state_dim = c.action_dim = 21;
  c.chunk_size = c.n_action_steps = 10;
  c.dim_model = 64;
  c.n_heads = 4;
  c.dim_feedforward = 128;
  c.n_encoder_layers = 2;
  c.n_vae_encoder_layers = 1;
  c.backbone_width = lerobot_backbone ? 64 : 16;
  c.frozen_backbone_norm = lerobot_backbone;
  c.cameras = {"cam0", "cam1"};
  c.image_height = 64;
  c.image_width = 96;
  NormStats s = NormStats::imagenet_images(c.cameras);
  for (int k = 0; k < 21; ++k) {
    s.state_mean.push_back(0.05f * k);
    s.state_std.push_back(0.5f + 0.01f * k);
    s.action_mean.push_back(-0.02f * k);
    s.action_std.push_back(1.5f);
  }
  s.image_mean["cam1"] = {0.5f, 0.4f, 0.3f};  // not ImageNet: the stats must travel too
  const auto policy = ActPolicy::create(c, s, 21);
  const auto dir =
      fs::temp_directory_path() /
      ("avaloha_act_ref_" + std::to_string(lerobot_backbone) + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  policy.save(dir.string());
  // The inputs act_reference.py builds: state sin(0.3 + k), pixel (7x + 13y + 50c + 30cam) % 256.
  std::vector<float> state;
  for (int k = 0; k < 21; ++k)
    state.push_back(static_cast<float>(std::sin(0.3 + k)));
  std::vector<std::vector<std::uint8_t>> imgs(2);
  std::vector<hal::FrameView> frames;
  for (int cam = 0; cam < 2; ++cam) {
    auto& im = imgs[cam];
    im.resize(64 * 96 * 3);
    for (int y = 0; y < 64; ++y)
      for (int x = 0; x < 96; ++x)
        for (int ch = 0; ch < 3; ++ch)
          im[(y * 96 + x) * 3 + ch] =
              static_cast<std::uint8_t>((x * 7 + y * 13 + ch * 50 + cam * 30) % 256);
    frames.push_back({im.data(), 96, 64, 0, 0});
  }
  const auto ours = policy.predict_chunk(state, frames);
  const auto out = python("predict " + dir.string());
  nlohmann::json theirs;
  try {
    theirs = nlohmann::json::parse(out);
  } catch (const std::exception&) {
    FAIL() << "act_reference.py: " << out;
  }
  ASSERT_EQ(theirs.size(), ours.size());
  double worst = 0;
  for (std::size_t i = 0; i < ours.size(); ++i)
    worst = std::max(worst, std::fabs(theirs[i].get<double>() - ours[i]));
  EXPECT_LT(worst, 1e-4) << "largest difference over the " << ours.size() << " actions";
}

INSTANTIATE_TEST_SUITE_P(Backbones, ActReference, ::testing::Values(false, true),
                         [](const auto& param_info) {
                           return param_info.param ? "torchvision_frozen_bn" : "from_scratch";
                         });

}  // namespace
}  // namespace avaloha::act
