// `avaloha sim render` and `avaloha sim info` as a user runs them.
#include <sys/stat.h>
#include <sys/wait.h>

#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "host/episode_reader.hpp"
#include "support/deep_json.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace {

namespace fs = std::filesystem;
using avaloha::testing::scratch;
using avaloha::testing::scratch_path;

using avaloha::testing::Run;
Run avaloha(const std::string& args) {
  return avaloha::testing::run_avaloha(args);
}

// One command over three programs: what avaloha lacks it hands over with the same arguments, and
// --help lists everything wherever it lives.
TEST(Programs, OneCommandListsAndReachesEverySubcommand) {
  const auto help = avaloha("--help");
  ASSERT_EQ(help.code, 0) << help.out;
  for (const char* sub : {"dxl", "sim", "run", "kin", "collect", "demo", "replay", "bench",
                          "bringup", "train", "eval"})
    EXPECT_NE(help.out.find(std::string("  ") + sub + " "), std::string::npos) << sub;
  const auto sim = avaloha("sim --help");
  EXPECT_NE(sim.out.find("render"), std::string::npos) << sim.out;
  EXPECT_NE(sim.out.find("gaze"), std::string::npos) << sim.out;
  // Handed to avaloha-media / avaloha-learn: their own options come back.
  const auto render = avaloha("sim render --help");
  EXPECT_EQ(render.code, 0) << render.out;
  EXPECT_NE(render.out.find("--steps"), std::string::npos) << render.out;
  const auto train = avaloha("train --help");
  EXPECT_EQ(train.code, 0) << train.out;
  EXPECT_NE(train.out.find("--preset"), std::string::npos) << train.out;
}

TEST(Programs, AProgramMissingBesideAvalohaIsNamedWithHowToBuildIt) {
  const auto dir = scratch_path("alone");
  fs::create_directories(dir);
  fs::copy_file(AVALOHA_CLI_EXE, dir / "avaloha");
  fs::permissions(dir / "avaloha", fs::perms::owner_all);
  const auto r = avaloha::testing::run_command((dir / "avaloha").string() + " demo --out " +
                                               (dir / "demo").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("avaloha-media"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ninja -C build avaloha-media"), std::string::npos) << r.out;
  const auto kin = avaloha::testing::run_command((dir / "avaloha").string() + " kin chains");
  EXPECT_EQ(kin.code, 0) << "what avaloha has runs alone: " << kin.out;
}

TEST(SimCli, RenderWritesEveryCameraAContactSheetAndAVideo) {
  const auto out = scratch_path("render");
  const auto r = avaloha(
      "sim render --task thread_needle --seed 3 --width 80 --height 60 --steps 3 --json --out " +
      out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(j["cameras"].size(), 6u);
  for (const auto& f : j["files"])
    EXPECT_GT(fs::file_size(f.get<std::string>()), 100u) << f;
  EXPECT_GT(fs::file_size(out / "contact_sheet.png"), 1000u);
  EXPECT_GT(fs::file_size(out / "episode.mp4"), 1000u);
  EXPECT_EQ(j["steps"], 3);
  const auto two =
      avaloha("sim render --task thread_needle --two-arm --width 80 --height 60 --json --out " +
              (out / "two").string());
  ASSERT_EQ(two.code, 0) << two.out;
  EXPECT_EQ(nlohmann::json::parse(two.out.substr(two.out.find('{')))["cameras"].size(), 4u);
}

TEST(SimCli, ActionsFileIsReplayedAndCheckedLineByLine) {
  const auto out = scratch_path("actions");
  fs::create_directories(out);
  {
    std::ofstream a(out / "ok.csv");
    for (int k = 0; k < 3; ++k) {
      a << "0,-0.082,1.06,0,-0.953,0,1,0,-0.082,1.06,0,-0.953,0,1,0,-0.8,0.8,0,0.5,0,0\n";
    }
    std::ofstream b(out / "bad.csv");
    b << "0,1,2\n";
  }
  auto r = avaloha("sim render --task peg_insertion --width 64 --height 48 --out " + out.string() +
                   " --actions " + (out / "ok.csv").string());
  EXPECT_EQ(r.code, 0) << r.out;
  r = avaloha("sim render --task peg_insertion --width 64 --height 48 --out " + out.string() +
              " --actions " + (out / "bad.csv").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("bad.csv:1: 3 values, expected 21"), std::string::npos) << r.out;
}

TEST(SimCli, BadInputGivesClearErrors) {
  auto r = avaloha("sim render --task make_coffee");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("make_coffee"), std::string::npos) << r.out;
  r = avaloha("sim render --task peg_insertion --width 5000");
  EXPECT_NE(r.code, 0);
  r = avaloha("sim render --task peg_insertion --gl vulkan");
  EXPECT_NE(r.code, 0);
  r = avaloha("sim render --task peg_insertion --model-dir /nonexistent --out " +
              scratch_path("bad").string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("/nonexistent/scene.xml"), std::string::npos) << r.out;
  r = avaloha("sim info --task hook_package --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["max_stage"], 4);
  EXPECT_EQ(j["episode_length"], 300);
}

#ifdef AVALOHA_WITH_KIN
// Closed loop through the physics: look-at + DLS each tick, position servos, gravity.
TEST(SimCli, GazeTurnsTheZedOntoEachPoint) {
  const auto out = scratch_path("gaze");
  const auto r = avaloha(
      "sim gaze --points '-0.15,0.05,0.05;0.15,0.05,0.05' --steps-per-point 40 "
      "--width 64 --height 48 --json --out " +
      out.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  ASSERT_EQ(j["points"].size(), 2u);
  for (const auto& p : j["points"]) {
    EXPECT_LT(p["commanded_gaze_error_rad"].get<double>(), 0.01) << p;
    // What is left is servo sag under gravity with the authors' gains (docs/KINEMATICS.md).
    EXPECT_LT(p["final_gaze_error_rad"].get<double>(), 0.1) << p;
    EXPECT_NEAR(p["final_distance_m"].get<double>(), 0.35, 0.03) << p;
  }
  EXPECT_GT(fs::file_size(j["sheet"].get<std::string>()), 1000u);
  EXPECT_GT(fs::file_size(j["video"].get<std::string>()), 1000u);
  const auto bad = avaloha("sim gaze --points '1,2' --out " + out.string());
  EXPECT_EQ(bad.code, 2) << bad.out;
  EXPECT_NE(bad.out.find("--points"), std::string::npos) << bad.out;
}
#endif

TEST(RunCli, RunsTheLoopFromAConfigAndReportsItsTiming) {
  const auto out = scratch_path("run");
  fs::create_directories(out);
  const auto cfg = out / "run.json";
  std::ofstream(cfg) << "{\"task\": \"hook_package\", \"seed\": 2, \"ticks\": 30, \"out\": \""
                     << out.string() << "\"}";
  const auto r = avaloha("run --json --config " + cfg.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(j["ticks"], 30);
  EXPECT_EQ(j["stop"], "ticks done");
  EXPECT_GT(j["real_time_factor"].get<double>(), 1.0);
  EXPECT_EQ(j["stages"]["tick_work"]["count"], 30);
  std::ifstream csv(j["trajectory"].get<std::string>());
  std::string line;
  int lines = 0;
  while (std::getline(csv, line))
    ++lines;
  EXPECT_EQ(lines, 31);  // header + one row per tick
  EXPECT_TRUE(fs::exists(out / "timing.json"));
}

TEST(RunCli, BadConfigsNameWhatIsWrong) {
  const auto out = scratch_path("run_bad");
  fs::create_directories(out);
  struct Case {
    std::string text, says;
  };
  for (const Case& c :
       {Case{"{\"backend\": \"hardware\"}", "backend 'hardware'"},
        Case{"{\"ticks\": \"many\"}", "'ticks' must be a whole number"},
        Case{"{\"ticks\": 3.7}", "'ticks' must be a whole number in 0..1000000000 (got 3.7)"},
        Case{"{\"ticks\": 5, \"seed\": -1}", "'seed' must be a whole number"},
        Case{"{\"ticks\": 1e400}", "not valid JSON"},
        Case{"{\"ticks\": 5, \"record\": {\"episode\": \"e.hdf5\", \"queue_ticks\": 100000}}",
             "'queue_ticks' must be a whole number in 1..256"},
        Case{"{\"ticks\": 5, \"ik\": {\"gain\": 1}}", "ik: unknown key 'gain'"},
        Case{"{\"ticks\": 5, \"backend\": \"hil\", \"cameras\": {\"render\": true}}",
             "cameras.render is for the sim backend"},
        Case{"{\"ticks\": 5, \"controller\": {\"type\": \"scripted\"}, \"backend\": \"hil\"}",
             "use backend sim"},
        Case{"{\"ticks\": 5, \"controller\": {\"type\": \"dance\"}}", "controller.type 'dance'"},
        Case{"{not json", "not valid JSON: parse error at line 1, column 3"},
        Case{"{\"ticks\": 5, \"record\": {\"episode\": \"e.hdf5\", \"on_error\": \"retry\"}}",
             "'on_error' must be stop or continue"},
        Case{"{\"ticks\": 5, \"task\": \"juggling\"}", "juggling"}}) {
    const auto cfg = out / "bad.json";
    std::ofstream(cfg) << c.text;
    const auto r = avaloha("run --config " + cfg.string());
    EXPECT_EQ(r.code, 2) << c.text << "\n" << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.text << "\n" << r.out;
  }
  EXPECT_EQ(avaloha("run --config /nonexistent.json").code, 2);
  const auto folder = avaloha("run --config " + out.string());
  EXPECT_EQ(folder.code, 2);
  EXPECT_NE(folder.out.find("is a folder, not a file"), std::string::npos) << folder.out;
  for (const auto& s : {"{\"ticks\": 1e400}", "{not json"}) {
    std::ofstream(out / "bad.json") << s;
    const auto r = avaloha("run --config " + (out / "bad.json").string());
    EXPECT_EQ(r.out.find("[json.exception"), std::string::npos) << "nlohmann's tag: " << r.out;
  }
}

// Every whole number's lower bound, 0 and 1 included (nlohmann stores them unsigned, and that
// path skipped the lower bound), and files that are not files: each a one-line error that
// names the file, never a hang on a FIFO or a read of /dev/zero without end.
TEST(RunCli, LowerBoundsHoldForZeroAndOneAndFilesThatAreNotFilesAreNamed) {
  const auto out = scratch_path("bounds");
  fs::create_directories(out);
  struct Case {
    std::string text, says;
  };
  const std::string teleop = R"("controller": {"type": "teleop", "teleop": {"browser": {)";
  for (const Case& c : {
           Case{R"({"ticks": 5, "cameras": {"render": true, "width": 1}})",
                "'width' must be a whole number in 16..1280 (got 1)"},
           Case{R"({"ticks": 5, "record": {"episode": "e.hdf5", "queue_ticks": 0}})",
                "'queue_ticks' must be a whole number in 1..256 (got 0)"},
           Case{"{\"ticks\": 5, " + teleop + R"("fps": 0}}}})",
                "'fps' must be a whole number in 1..120 (got 0)"},
           Case{"{\"ticks\": 5, " + teleop + R"("bitrate_kbps": 0}}}})",
                "'bitrate_kbps' must be a whole number in 100..100000 (got 0)"},
       }) {
    std::ofstream(out / "bad.json") << c.text;
    const auto r = avaloha("run --config " + (out / "bad.json").string());
    EXPECT_EQ(r.code, 2) << c.text << "\n" << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.text << "\n" << r.out;
  }
  ASSERT_EQ(::mkfifo((out / "fifo.json").c_str(), 0600), 0);
  for (const auto& [path, says] :
       {std::pair<std::string, std::string>{"/dev/zero", "is a character device, not a file"},
        {(out / "fifo.json").string(), "is a FIFO, not a file"}}) {
    const auto config = avaloha("run --config " + path);
    EXPECT_EQ(config.code, 2) << config.out;
    EXPECT_NE(config.out.find("--config " + path + " " + says), std::string::npos) << config.out;
    // The same file as a replay's actions (a rows file).
    std::ofstream(out / "run.json")
        << R"({"ticks": 5, "controller": {"type": "replay", "actions": ")" << path
        << R"("}, "out": ")" << out.string() << R"("})";
    const auto rows = avaloha("run --config " + (out / "run.json").string());
    EXPECT_EQ(rows.code, 2) << rows.out;
    EXPECT_NE(rows.out.find("rows file " + path + " " + says), std::string::npos) << rows.out;
  }
  // A binary file as the actions: its bytes are shown escaped, never raw to the terminal.
  std::ofstream(out / "binary.csv", std::ios::binary) << "0.1,\x1b[2J\x01\xff,0.3\n";
  std::ofstream(out / "run.json") << R"({"ticks": 5, "controller": {"type": "replay", "actions": ")"
                                  << (out / "binary.csv").string() << R"("}, "out": ")"
                                  << out.string() << R"("})";
  const auto binary = avaloha("run --config " + (out / "run.json").string());
  EXPECT_EQ(binary.code, 2) << binary.out;
  EXPECT_EQ(binary.out.find('\x1b'), std::string::npos) << "an ESC reached the terminal";
  EXPECT_NE(binary.out.find("'\\x1b[2J\\x01\\xff' is not a finite number"), std::string::npos)
      << binary.out;
  // Nested past any config's depth: refused as it is read, not a crash of whoever walks it.
  avaloha::testing::write_deep_json(out / "deep.json", "ticks");
  const auto deep = avaloha("run --config " + (out / "deep.json").string());
  EXPECT_EQ(deep.code, 2) << deep.out.substr(0, 400);
  EXPECT_NE(deep.out.find("nests deeper than 256 levels"), std::string::npos)
      << deep.out.substr(0, 400);
}

// Found only when the loop starts (a replay whose rows do not fit the arms): bad input, exit 2,
// and nothing under the episode's name, not even a 0-tick file.
TEST(RunCli, ARunThatCannotStartExitsTwoAndLeavesNoEpisode) {
  const auto out = scratch_path("no_start");
  fs::create_directories(out);
  std::ofstream(out / "two.csv") << "0.1,0.2\n";
  std::ofstream(out / "run.json") << "{\"ticks\": 5, \"controller\": {\"type\": \"replay\", "
                                     "\"actions\": \""
                                  << (out / "two.csv").string()
                                  << "\"}, \"record\": {\"episode\": \""
                                  << (out / "ep" / "episode_{n}.hdf5").string()
                                  << "\"}, \"out\": \"" << out.string() << "\"}";
  const auto r = avaloha("run --config " + (out / "run.json").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("could not start: controller replay: replay row 1 has 2 values"),
            std::string::npos)
      << r.out;
  EXPECT_TRUE(fs::is_empty(out / "ep")) << "a run that never ticked keeps no episode";
  EXPECT_FALSE(fs::exists(out / "trajectory.csv"));
}

// A disk that fills while recording: a small tmpfs mounted in a private mount namespace (unshare,
// no root needed where user namespaces are allowed). Recording stops at the first tick whose
// space cannot be had, says so once, and what was written is an episode that opens and reads.
TEST(RunCli, ADiskThatFillsStopsRecordingOnceAndLeavesAReadableEpisode) {
  const auto out = scratch_path("disk_full");
  const auto mnt = out / "small";
  fs::create_directories(mnt);
  if (avaloha::testing::run_command("unshare -rm sh -c 'mount -t tmpfs -o size=3m tmpfs " +
                                    mnt.string() + "'")
          .code != 0)
    GTEST_SKIP() << "needs unshare -rm (user and mount namespaces) to mount a small tmpfs";
  constexpr int kQueue = 4;
  for (const std::string on_error : {"stop", "continue"}) {
    const auto cfg = out / ("run_" + on_error + ".json");
    std::ofstream(cfg) << "{\"ticks\": 200, \"cameras\": {\"render\": true, \"width\": 320, "
                          "\"height\": 240}, \"record\": {\"episode\": \""
                       << (mnt / "episode_{n}.hdf5").string() << "\", \"queue_ticks\": " << kQueue
                       << ", \"on_error\": \"" << on_error << "\"}, \"out\": \"" << mnt.string()
                       << "\"}";
    // The tmpfs lives as long as the namespace: run, then copy what it kept out of it.
    const auto kept = out / ("kept_" + on_error);
    const auto r = avaloha::testing::run_command(
        "unshare -rm sh -c 'mount -t tmpfs -o size=3m tmpfs " + mnt.string() + " && " +
        AVALOHA_CLI_EXE + " run --json --config " + cfg.string() + "; rc=$?; mkdir -p " +
        kept.string() + " && cp " + mnt.string() + "/* " + kept.string() + "/; exit $rc'");
    EXPECT_EQ(r.code, 1) << on_error << ": " << r.out;
    EXPECT_EQ(r.out.find("HDF5-DIAG"), std::string::npos) << "no library diagnostics";
    const std::string says = "recording stopped at tick ";
    const auto at = r.out.find("avaloha run: episode: " + says);
    ASSERT_NE(at, std::string::npos) << r.out;
    EXPECT_NE(r.out.find("the disk is full"), std::string::npos) << r.out;
    EXPECT_EQ(r.out.find("avaloha run: episode:", at + 1), std::string::npos) << "said once";
    const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{'), at - r.out.find('{')));
    const int stopped_at = std::stoi(r.out.substr(at + 22 + says.size()));
    EXPECT_GT(stopped_at, 0);
    EXPECT_LT(stopped_at, 200);
    EXPECT_EQ(j["episode"]["recorded_ticks"], stopped_at);
    // The writer is a thread behind a queue and the loop never waits on the disk: stop ends the
    // run once the loop hears of it, at most the queue's ticks (and any dropped) past it.
    const int ticks = j["ticks"].get<int>();
    if (on_error == "stop") {
      EXPECT_GE(ticks, stopped_at);
      EXPECT_LE(ticks, stopped_at + kQueue + 1 + j["episode"]["dropped_ticks"].get<int>())
          << "stop ends the run within the queue's ticks of where recording stopped";
    } else {
      EXPECT_EQ(ticks, 200) << "continue runs on";
    }
    EXPECT_EQ(j["stop"], on_error == "stop" ? "recording failed" : "ticks done");
    EXPECT_FALSE(fs::exists(kept / "episode_0.hdf5")) << "a cut episode never gets its name";
    const avaloha::host::EpisodeReader ep((kept / "episode_0.hdf5.partial").string());
    EXPECT_EQ(ep.ticks(), stopped_at);
    EXPECT_EQ(ep.qpos().size(), static_cast<std::size_t>(stopped_at) * 21);
    EXPECT_NE(ep.text_attribute("recording_stopped").find("the disk is full"), std::string::npos);
    std::vector<std::uint8_t> rgb;
    int w = 0, h = 0;
    ep.frame(ep.cameras().front(), stopped_at - 1, rgb, w, h);
    EXPECT_EQ(w, 320);
    // The report files still fit beside it (the reserve was given back at the close).
    std::ifstream csv(kept / "trajectory.csv");
    std::string line;
    int lines = 0;
    while (std::getline(csv, line))
      ++lines;
    EXPECT_EQ(lines, j["ticks"].get<int>() + 1);
    std::ifstream timing(kept / "timing.json");
    EXPECT_TRUE(nlohmann::json::accept(timing)) << "timing.json is whole";
  }
}

}  // namespace
