// The round trip HDF5 -> LeRobot v3.0 -> ACT's training set: what `avaloha train` reads from the
// export is what it reads from the HDF5 folder, state and action bit for bit and every camera
// frame within H.264's loss at CRF 30; and training runs on it. On ctest's lerobot_export fixture.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "app/lerobot_dataset.hpp"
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

// --trainer lerobot: lerobot-train gets the preset's sizes and the file's rates, and a dataset of
// exactly the configuration's cameras (it trains on every camera a dataset has). LeRobot is not
// installed here: /bin/false and /bin/true stand where lerobot-train would, for the two endings.
TEST(LeRobotTrain, TheLeRobotTrainerExportsOnlyTheConfigurationsCamerasWithThePresetsSizes) {
  ASSERT_TRUE(fs::exists(kFixture / "ready")) << "run through ctest (the lerobot_export fixture)";
  const auto out = scratch("lerobot_trainer");
  const std::string base = "train --trainer lerobot --dataset " + (kFixture / "hdf5").string() +
                           " --cameras AV --steps 300 --batch 4 --chunk 20 --lr 3e-5 --codec "
                           "h264 --out " +
                           out.string();
  const std::string common = base + " --preset compact";
  const auto dry = run_avaloha(common + " --dry-run --json");
  ASSERT_EQ(dry.code, 0) << dry.out;
  const auto plan = nlohmann::json::parse(dry.out.substr(dry.out.find('{')));
  EXPECT_TRUE(plan["export_needed"].get<bool>());
  std::set<std::string> argv;
  for (const auto& a : plan["argv"])
    argv.insert(a.get<std::string>());
  for (const std::string& want : std::vector<std::string>{
           "--policy.type=act", "--policy.push_to_hub=false", "--policy.dim_model=256",
           "--policy.n_encoder_layers=2", "--policy.dim_feedforward=1024", "--policy.chunk_size=20",
           "--policy.n_action_steps=20", "--policy.optimizer_lr=3e-05", "--steps=300",
           "--batch_size=4", "--dataset.root=" + (out / "lerobot_dataset").string(),
           "--output_dir=" + (out / "lerobot").string()})
    EXPECT_TRUE(argv.count(want)) << want << " in " << dry.out;
  EXPECT_FALSE(fs::exists(out / "lerobot_dataset")) << "a dry run writes nothing";

  const auto failed = run_avaloha(common + " --lerobot-train /bin/false");
  EXPECT_EQ(failed.code, 1) << failed.out;
  EXPECT_NE(failed.out.find("/bin/false exited with 1"), std::string::npos) << failed.out;
  const auto d = app::read_lerobot_dataset((out / "lerobot_dataset").string());
  EXPECT_EQ(d.cameras, (std::vector<std::string>{"observation.images.zed_cam_left",
                                                 "observation.images.zed_cam_right"}));
  EXPECT_EQ(d.episodes, 2);
  // The export is made once: a second run trains on it.
  const auto again = run_avaloha(common + " --lerobot-train /bin/true --json");
  EXPECT_EQ(again.code, 0) << again.out;
  EXPECT_TRUE(fs::exists(out / "train_log.json"));

  for (const auto& [args, says] : std::vector<std::pair<std::string, std::string>>{
           {" --preset small", "--preset small is avaloha's own"},
           {" --lerobot-train /nonexistent/lerobot-train",
            "/nonexistent/lerobot-train is not installed here"}}) {
    const auto r = run_avaloha((args.find("--preset") != std::string::npos ? base : common) + args);
    EXPECT_EQ(r.code, 2) << args << ": " << r.out;
    EXPECT_NE(r.out.find(says), std::string::npos) << args << ": " << r.out;
  }
  // A LeRobot dataset with more cameras than the configuration is refused, not trained on all.
  const auto six =
      run_avaloha("train --trainer lerobot --dry-run --preset compact --dataset " +
                  (kFixture / "live").string() + " --cameras AV --out " + (out / "six").string());
  EXPECT_EQ(six.code, 2) << six.out;
  EXPECT_NE(six.out.find("has other cameras than AV"), std::string::npos) << six.out;
  fs::remove_all(out);
}

}  // namespace
}  // namespace avaloha::testing
