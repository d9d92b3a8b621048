// The round trip HDF5 -> LeRobot v3.0 -> ACT's training set: what `avaloha train` reads from the
// export is what it reads from the HDF5 folder, state and action bit for bit and every camera
// frame within H.264's loss at CRF 30; and training runs on it. On ctest's lerobot_export fixture.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "app/lerobot_training_set.hpp"
#include "host/act/train.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;

const fs::path kFixture = AVALOHA_LEROBOT_FIXTURE;

TEST(LeRobotTrain, TheExportGivesTheSameSamplesAsTheHdf5StateAndActionBitForBit) {
  ASSERT_TRUE(fs::exists(kFixture / "ready")) << "run through ctest (the lerobot_export fixture)";
  const std::vector<std::string> cams = {"zed_cam_left", "zed_cam_right", "overhead_cam"};
  const auto a = act::load_dataset((kFixture / "hdf5").string(), cams, 96, 128);
  const auto b = app::load_lerobot_training_set((kFixture / "lerobot").string(), cams, 96, 128);
  EXPECT_TRUE(app::is_lerobot_dataset((kFixture / "lerobot").string()));
  EXPECT_FALSE(app::is_lerobot_dataset((kFixture / "hdf5").string()));
  ASSERT_EQ(a.episodes.size(), b.episodes.size());
  EXPECT_EQ(a.state_dim, b.state_dim);
  EXPECT_EQ(a.action_dim, b.action_dim);
  double worst = 0;
  for (std::size_t e = 0; e < a.episodes.size(); ++e) {
    const auto& x = a.episodes[e];
    const auto& y = b.episodes[e];
    ASSERT_EQ(x.length, y.length);
    EXPECT_EQ(x.state, y.state) << "episode " << e;
    EXPECT_EQ(x.action, y.action) << "episode " << e;
    ASSERT_EQ(x.frames.size(), y.frames.size());
    for (std::size_t c = 0; c < x.frames.size(); ++c) {
      ASSERT_EQ(x.frames[c].size(), y.frames[c].size());
      const std::size_t frame = 96 * 128 * 3;
      for (std::size_t f = 0; f < x.frames[c].size(); f += frame) {
        double sum = 0;
        for (std::size_t i = f; i < f + frame; ++i)
          sum += std::abs(static_cast<int>(x.frames[c][i]) - static_cast<int>(y.frames[c][i]));
        worst = std::max(worst, sum / frame);
      }
    }
  }
  // H.264 at CRF 30 on 96x128 renders: every frame within a few levels of 255 on average.
  EXPECT_LT(worst, 12.0);
  std::cout << "worst frame's mean absolute error: " << worst << " of 255\n";
}

TEST(LeRobotTrain, TrainRunsOnTheExportAndNamesACameraItLacks) {
  ASSERT_TRUE(fs::exists(kFixture / "ready")) << "run through ctest (the lerobot_export fixture)";
  const auto out = scratch("lerobot_train");
  const auto r = run_avaloha("train --dataset " + (kFixture / "lerobot").string() +
                             " --cameras AV --steps 2 --batch 2 --json --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_TRUE(fs::exists(out / "checkpoints" / "000002" / "pretrained_model"));
  EXPECT_THROW(
      app::load_lerobot_training_set((kFixture / "lerobot").string(), {"cam_high"}, 96, 128),
      std::runtime_error);
  fs::remove_all(out);
}

}  // namespace
}  // namespace avaloha::testing
