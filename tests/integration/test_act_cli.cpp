// `avaloha train` and `avaloha eval` as a user runs them: a tiny model on a collected episode,
// checkpoints and resume, rollouts with the stage table, and the mistakes users make.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/file.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "support/run_cli.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

class ActCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("avaloha_act_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    const auto r = run_avaloha("collect --task peg_insertion --episodes 1 --cameras 48x64 " +
                               std::string("--two-arm --out ") + (dir_ / "data").string());
    ASSERT_EQ(r.code, 0) << r.out;
    const auto n = run_avaloha("collect --task peg_insertion --episodes 1 --cameras none --out " +
                               (dir_ / "nocams").string());
    ASSERT_EQ(n.code, 0) << n.out;
  }
  static std::string train_args(const std::string& out, int steps) {
    return "train --dataset " + (dir_ / "data").string() +
           " --cameras AV --preset tiny --image 48x64 --chunk 10 --batch 2 --lr 1e-3 --steps " +
           std::to_string(steps) + " --checkpoint-every 5 --log-every 5 --out " + out;
  }
  static fs::path dir_;
};
fs::path ActCli::dir_;

TEST_F(ActCli, TrainsSavesResumesAndEvaluates) {
  const auto out = (dir_ / "train").string();
  auto r = run_avaloha(train_args(out, 10));
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("step 5/10"), std::string::npos) << r.out;
  for (const char* step : {"000005", "000010"})
    EXPECT_TRUE(
        fs::exists(fs::path(out) / "checkpoints" / step / "pretrained_model" / "model.safetensors"))
        << step;
  EXPECT_TRUE(fs::exists(fs::path(out) / "checkpoints" / "last"));
  r = run_avaloha(train_args(out, 15) + " --resume --json");
  ASSERT_EQ(r.code, 0) << r.out;
  json log;
  std::ifstream(fs::path(out) / "train_log.json") >> log;
  EXPECT_EQ(log["first_step"], 10) << "resumed, not restarted";
  EXPECT_EQ(log["last_step"], 15);
  EXPECT_GT(log["samples_per_s"].get<double>(), 0.0);

  const auto ev = (dir_ / "eval").string();
  r = run_avaloha("eval --checkpoint " + out + "/checkpoints/000015 --checkpoint " + out +
                  "/checkpoints/000010 --episodes 2 --jobs 2 --ticks 12 --videos 1 --dataset " +
                  (dir_ / "data").string() + " --out " + ev);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("| checkpoint | touch | grasp | contact | insert |"), std::string::npos)
      << r.out;
  json report;
  std::ifstream(fs::path(ev) / "eval.json") >> report;
  ASSERT_EQ(report["rollouts"].size(), 4u) << "2 episodes x 2 checkpoints";
  for (const auto& ro : report["rollouts"]) {
    EXPECT_EQ(ro["ticks"], 12);
    EXPECT_GE(ro["seed"].get<int>(), 1000) << "evaluation seeds are not training seeds";
    EXPECT_GT(ro["inferences"].get<int>(), 0);
  }
  EXPECT_EQ(report["percent"].size(), 2u);
  EXPECT_TRUE(fs::exists(fs::path(ev) / "stages.csv"));
  EXPECT_TRUE(fs::exists(fs::path(ev) / "stages.png"));
  ASSERT_EQ(report["videos"].size(), 1u);
  EXPECT_TRUE(fs::exists(report["videos"][0].get<std::string>()));
}

TEST_F(ActCli, TwoArmConfigurationsTrainOnTheRerenderAndRollOutInTheTwoArmScene) {
  const auto out = (dir_ / "wrist").string();
  auto r = run_avaloha("train --dataset " + (dir_ / "data").string() +
                       "_2arms --cameras Wrist --preset tiny --image 48x64 --chunk 10 --batch 2 "
                       "--steps 3 --out " +
                       out);
  ASSERT_EQ(r.code, 0) << r.out;
  r = run_avaloha("eval --checkpoint " + out +
                  "/checkpoints/last --episodes 1 --jobs 1 --ticks 8 " + "--videos 0 --out " +
                  (dir_ / "wrist_eval").string());
  ASSERT_EQ(r.code, 0) << r.out;
  json report;
  std::ifstream(dir_ / "wrist_eval" / "eval.json") >> report;
  EXPECT_EQ(report["rollouts"][0]["ticks"], 8);
}

TEST_F(ActCli, TheHostLoopRunsACheckpointFromARunConfig) {
  const auto out = (dir_ / "for_run").string();
  ASSERT_EQ(run_avaloha(train_args(out, 2)).code, 0);
  const auto cfg = dir_ / "run_act.json";
  std::ofstream(cfg) << R"({"backend": "sim", "task": "peg_insertion", "seed": 1005, "ticks": 12,
    "cameras": {"render": true, "width": 64, "height": 48},
    "controller": {"type": "act", "checkpoint": ")"
                     << out << R"(/checkpoints/last/pretrained_model", "n_action_steps": 5},
    "out": ")" << (dir_ / "run_out").string()
                     << R"("})";
  auto r = run_avaloha("run --json --config " + cfg.string());
  ASSERT_EQ(r.code, 0) << r.out;
  json t;
  std::ifstream(dir_ / "run_out" / "timing.json") >> t;
  EXPECT_EQ(t["controller"], "act");
  EXPECT_EQ(t["ticks"], 12);
  EXPECT_EQ(t["safety"]["watchdog_holds"], 0) << "a chunk every 5 ticks, never late in lockstep";
  std::ofstream(cfg) << R"({"backend": "sim", "ticks": 2, "controller": {"type": "act",
    "checkpoint": "/nonexistent"}})";
  r = run_avaloha("run --config " + cfg.string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("controller (act)"), std::string::npos) << r.out;
}

// A disk that fills while a checkpoint is written (RLIMIT_FSIZE stands in for it: files past the
// limit fail to grow, as on a full disk): one line naming the checkpoint, no backtrace, no
// folder that looks complete and is not, and the run resumes from the last whole checkpoint.
TEST_F(ActCli, ADiskThatFillsDuringACheckpointLeavesOnlyWholeCheckpoints) {
  const auto out = (dir_ / "full").string();
  auto r = run_avaloha(train_args(out, 5));
  ASSERT_EQ(r.code, 0) << r.out;
  const auto ckpts = fs::path(out) / "checkpoints";
  const auto opt = fs::file_size(ckpts / "000005" / "training_state" / "optimizer.pt");
  // Room for the small files of a checkpoint, not for its optimizer state.
  const auto blocks = std::max<std::uintmax_t>(1, opt / 1024 / 2);
  r = run_command("trap '' XFSZ; ulimit -f " + std::to_string(blocks) + "; " +
                  std::string(AVALOHA_CLI_EXE) + " " + train_args(out, 10) + " --resume");
  EXPECT_NE(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("checkpoint 000010 could not be written"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("terminate called"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("frame #"), std::string::npos) << "no backtrace: " << r.out;
  EXPECT_FALSE(fs::exists(ckpts / "000010")) << "no folder that looks whole and is not";
  for (const auto& e : fs::directory_iterator(ckpts))
    EXPECT_EQ(e.path().filename().string().find(".partial"), std::string::npos) << e.path();
  r = run_avaloha(train_args(out, 10) + " --resume --json");
  ASSERT_EQ(r.code, 0) << r.out;
  json log;
  std::ifstream(fs::path(out) / "train_log.json") >> log;
  EXPECT_EQ(log["first_step"], 5) << "resumed from the last whole checkpoint";
  EXPECT_TRUE(fs::exists(ckpts / "000010" / "training_state" / "optimizer.pt"));
}

TEST_F(ActCli, AFullDiskADamagedStateAndASecondTrainingAreEachOneLineAndExitTwo) {
  // A real full disk (a small tmpfs in a private mount namespace), not a file size limit: the
  // optimizer's state is what does not fit. libtorch's own file writer threw from its
  // destructor there and ended in std::terminate with a backtrace.
  const auto out = (dir_ / "tmpfs_probe").string();
  auto r = run_avaloha(train_args(out, 5));
  ASSERT_EQ(r.code, 0) << r.out;
  const auto ckpt = fs::path(out) / "checkpoints" / "000005";
  const auto opt = fs::file_size(ckpt / "training_state" / "optimizer.pt");
  std::uintmax_t model = 0;
  for (const auto& e : fs::recursive_directory_iterator(ckpt / "pretrained_model"))
    if (e.is_regular_file()) model += e.file_size();
  const auto mnt = dir_ / "small";
  fs::create_directories(mnt);
  if (run_command("unshare -rm sh -c 'mount -t tmpfs -o size=1m tmpfs " + mnt.string() + "'")
          .code != 0) {
    GTEST_SKIP() << "needs unshare -rm (user and mount namespaces) to mount a small tmpfs";
  }
  // A disk with room for the model and half the optimizer's state.
  const auto room_k = (model + opt / 2) / 1024 + 256;
  r = run_command("unshare -rm sh -c 'mount -t tmpfs -o size=" + std::to_string(room_k) +
                  "k tmpfs " + mnt.string() + " && " + AVALOHA_CLI_EXE + " " +
                  train_args((mnt / "run").string(), 5) + "'");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("checkpoint 000005 could not be written"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("terminate called"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("frame #"), std::string::npos) << "no backtrace: " << r.out;

  // A damaged optimizer state to resume from: named, one line.
  const auto damaged = (dir_ / "damaged").string();
  ASSERT_EQ(run_avaloha(train_args(damaged, 5)).code, 0);
  std::ofstream(fs::path(damaged) / "checkpoints" / "000005" / "training_state" / "optimizer.pt",
                std::ios::trunc)
      << "not a torch archive";
  r = run_avaloha(train_args(damaged, 10) + " --resume");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_EQ(r.out.find("terminate called"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("frame #"), std::string::npos) << "no backtrace: " << r.out;
  EXPECT_NE(r.out.find("optimizer.pt"), std::string::npos) << r.out;

  // A second training on the same --out while another holds it: refused by name. The other is
  // this test, holding the folder's lock as a running `avaloha train` does (flock, its pid).
  const auto busy = dir_ / "busy";
  fs::create_directories(busy);
  const int fd = ::open((busy / ".train.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0);
  const auto me = std::to_string(::getpid());
  ASSERT_EQ(::pwrite(fd, me.data(), me.size(), 0), static_cast<ssize_t>(me.size()));
  r = run_avaloha(train_args(busy.string(), 5));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("is being trained by another avaloha train (pid " + me + ")"),
            std::string::npos)
      << r.out;
  EXPECT_FALSE(fs::exists(busy / "checkpoints")) << "nothing written";
  ::close(fd);  // the lock goes with its holder: now it trains
  EXPECT_EQ(run_avaloha(train_args(busy.string(), 5)).code, 0);
}

TEST_F(ActCli, MistakesAreNamed) {
  auto r = run_avaloha("train --dataset " + (dir_ / "data").string() +
                       " --cameras Wrist --preset tiny --image 48x64 --steps 1 --out " +
                       (dir_ / "bad").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("2-arm configuration (14 joints"), std::string::npos) << r.out;
  r = run_avaloha("train --dataset " + (dir_ / "nocams").string() +
                  " --cameras AV --preset tiny --image 48x64 --steps 1 --out " +
                  (dir_ / "bad").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("has no camera zed_cam_left"), std::string::npos) << r.out;
  r = run_avaloha("train --dataset " + (dir_ / "data").string() + " --cameras Zed --out x");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--cameras: camera configuration 'Zed'"), std::string::npos) << r.out;
  r = run_avaloha("train --dataset " + (dir_ / "data").string() + " --preset huge --out x");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--preset 'huge'"), std::string::npos) << r.out;
  r = run_avaloha("eval --checkpoint " + (dir_ / "nothing").string() + " --episodes 1");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("config.json"), std::string::npos) << r.out;
  const auto out = (dir_ / "seeds").string();
  ASSERT_EQ(run_avaloha(train_args(out, 1)).code, 0);
  r = run_avaloha("eval --checkpoint " + out + "/checkpoints/last --episodes 2 --seed-start 0 " +
                  "--dataset " + (dir_ / "data").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("seed 0 was a training seed"), std::string::npos) << r.out;
}

TEST_F(ActCli, PredictPrintsTheRawChunkOfARecordedTickAndInfoSaysWhatLeRobotCanLoad) {
  const auto out = (dir_ / "predict").string();
  ASSERT_EQ(run_avaloha(train_args(out, 5)).code, 0);
  const auto ck = out + "/checkpoints/last/pretrained_model";
  const auto episode = (dir_ / "data" / "episode_0.hdf5").string();
  const auto csv = (dir_ / "chunk.csv").string();
  auto r = run_avaloha("act predict --checkpoint " + ck + " --episode " + episode +
                       " --tick 3 --json --out " + csv);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto planned = json::parse(r.out);
  ASSERT_EQ(planned["actions"].size(), 10u) << "chunk 10";
  ASSERT_EQ(planned["actions"][0].size(), 21u);
  ASSERT_EQ(planned["normalised"].size(), 10u);
  EXPECT_EQ(planned["recorded_actions"].size(), 10u);
  EXPECT_EQ(planned["computation"], "inference_plan");
  std::ifstream f(csv);
  std::string header, line;
  std::getline(f, header);
  EXPECT_EQ(header.rfind("row,action_0,", 0), 0u) << header;
  EXPECT_NE(header.find(",normalised_20"), std::string::npos) << header;
  int rows = 0;
  while (std::getline(f, line))
    ++rows;
  EXPECT_EQ(rows, 10);
  // The training module's forward gives the same chunk; another tick another one.
  r = run_avaloha("act predict --checkpoint " + ck + " --episode " + episode +
                  " --tick 3 --module --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto module = json::parse(r.out);
  double worst = 0;
  for (std::size_t i = 0; i < 10; ++i)
    for (std::size_t k = 0; k < 21; ++k)
      worst = std::max(worst, std::fabs(planned["actions"][i][k].get<double>() -
                                        module["actions"][i][k].get<double>()));
  EXPECT_LT(worst, 1e-4);
  r = run_avaloha("act predict --checkpoint " + ck + " --episode " + episode + " --tick 30 --json");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(json::parse(r.out)["actions"], planned["actions"]);
  r = run_avaloha("act predict --checkpoint " + ck + " --episode " + episode + " --tick 3");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("mean |chunk - recorded action| over 10 rows"), std::string::npos) << r.out;

  r = run_avaloha("act info " + ck + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto info = json::parse(r.out);
  EXPECT_FALSE(info["lerobot_loadable"].get<bool>()) << "tiny's backbone is narrower than 64";
  EXPECT_EQ(info["type"], "avaloha_act");
  EXPECT_GT(info["parameters"].get<std::int64_t>(), 0);
  EXPECT_EQ(info["pipelines"]["policy_preprocessor.json"].size(), 4u);
  const auto& st =
      info["statistics"]["policy_postprocessor_step_0_unnormalizer_processor.safetensors"];
  for (const char* k : {"observation.state.mean", "observation.state.min", "action.count",
                        "observation.images.zed_cam_left.std"})
    EXPECT_TRUE(st.contains(k)) << k;
  r = run_avaloha("act info " + ck);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("LeRobot: cannot load it: its ResNet-18 has width 16"), std::string::npos)
      << r.out;

  // Mistakes.
  r = run_avaloha("act predict --checkpoint " + ck + " --episode " + episode + " --tick 100000");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("has ticks 0.."), std::string::npos) << r.out;
  r = run_avaloha("act predict --checkpoint " + ck + " --episode " +
                  (dir_ / "nocams" / "episode_0.hdf5").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("has no camera zed_cam_left"), std::string::npos) << r.out;
  r = run_avaloha("act info " + (dir_ / "nothing").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("not a checkpoint folder"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace avaloha::testing
