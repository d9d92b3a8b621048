// Scripted demonstrations, `avaloha collect` and `avaloha replay` as a user runs them: the
// demonstrator reaches full success on fixed seeds, an interrupted collection resumes without
// losing or repeating an episode, replay reproduces the recorded stage, the dataset reads back in
// h5py, and bad input says what is wrong.
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

json read_json(const fs::path& p) {
  std::ifstream f(p);
  return json::parse(f);
}

std::string bytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), {}};
}

json h5(const fs::path& file) {
  std::string out;
  FILE* f =
      popen(("/usr/bin/python3 " AVALOHA_CHECK_EPISODE " " + file.string() + " 2>&1").c_str(), "r");
  char buf[4096];
  while (f && fgets(buf, sizeof buf, f))
    out += buf;
  const int st = f ? pclose(f) : -1;
  EXPECT_EQ(WEXITSTATUS(st), 0) << out;
  return json::parse(out);
}

// Each demonstrator reaches the full stage at the last step on a few fixed seeds (no cameras).
struct DemoCase {
  const char* task;
  int first_seed;
  int episodes = 3;
};
// Named in ctest's list by task and seeds, not by the bytes of its pointer.
void PrintTo(const DemoCase& c, std::ostream* os) {
  *os << c.task << ", seeds " << c.first_seed << "-" << c.first_seed + c.episodes - 1;
}
class Demonstrator : public ::testing::TestWithParam<DemoCase> {};

TEST_P(Demonstrator, ReachesFullSuccessOnFixedSeeds) {
  const DemoCase c = GetParam();
  const auto dir = scratch_path(c.task);
  const std::string n = std::to_string(c.episodes);
  const auto r = run_avaloha(std::string("collect --task ") + c.task + " --episodes " + n +
                             " --first-seed " + std::to_string(c.first_seed) + " --max-attempts " +
                             n + " --cameras none --out " + dir.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto index = read_json(dir / "index.json");
  ASSERT_EQ(index["attempts"].size(), static_cast<std::size_t>(c.episodes));
  // A demonstration fits in the task's episode (the horizon a policy trained on it is given).
  const auto info = run_avaloha(std::string("sim info --json --task ") + c.task);
  ASSERT_EQ(info.code, 0) << info.out;
  const int horizon = json::parse(info.out)["episode_length"].get<int>();
  for (const auto& a : index["attempts"]) {
    EXPECT_LE(a["ticks"].get<int>(), horizon) << a.dump();
    EXPECT_TRUE(a["success"].get<bool>()) << a.dump();
    EXPECT_EQ(a["final_stage"], a["max_stage"]) << a.dump();
    EXPECT_TRUE(fs::exists(dir / a["file"].get<std::string>()));
  }
}

INSTANTIATE_TEST_SUITE_P(Tasks, Demonstrator,
                         ::testing::Values(DemoCase{"peg_insertion", 20},
                                           DemoCase{"slot_insertion", 30},
                                           DemoCase{"hook_package", 1},
                                           DemoCase{"pour_test_tube", 2},
                                           DemoCase{"thread_needle", 40}),
                         [](const auto& param_info) { return std::string(param_info.param.task); });

TEST(Collect, TheMainJobRunsAScriptedEpisodeAndSaysWhereItsOutputsAre) {
  const auto dir = scratch_path("demo");
  const auto r = run_avaloha("demo --width 64 --height 48 --out " + dir.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("stage reached: 4 of 4"), std::string::npos) << r.out;
  for (const char* f : {"episode_0.hdf5", "episode_0_cameras.mp4", "episode_0_sheet.png",
                        "episode_0_report.json"}) {
    EXPECT_TRUE(fs::exists(dir / f)) << f;
    EXPECT_NE(r.out.find((dir / f).string()), std::string::npos) << f << " is named";
  }
  const auto report = read_json(dir / "episode_0_report.json");
  EXPECT_TRUE(report["success"].get<bool>());
  EXPECT_GT(report["stages"]["ik"]["p50_us"].get<double>(), 0.0);
  // A second run adds an episode instead of overwriting the first.
  ASSERT_EQ(run_avaloha("demo --width 32 --height 24 --out " + dir.string()).code, 0);
  EXPECT_TRUE(fs::exists(dir / "episode_1.hdf5"));
}

TEST(Collect, AnInterruptedCollectionResumesWithoutLosingOrRepeatingEpisodes) {
  const auto dir = scratch_path("resume");
  const std::string common = "collect --task peg_insertion --cameras 48x64 --out " + dir.string();
  auto r = run_avaloha(common + " --episodes 2");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto first = read_json(dir / "index.json");
  ASSERT_EQ(first["attempts"].size(), 2u);
  const std::string ep0 = bytes(dir / "episode_0.hdf5"), ep1 = bytes(dir / "episode_1.hdf5");
  // What a crash leaves: a half-written episode (.partial) and a half-written index (.tmp).
  std::ofstream(dir / "episode_2.hdf5.partial") << "half an episode";
  std::ofstream(dir / "index.json.tmp") << "{\"attem";
  // And an episode written whole but killed before index.json took it (during its re-render).
  fs::copy_file(dir / "episode_1.hdf5", dir / "episode_2.hdf5");
  r = run_avaloha(common + " --episodes 4");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("resuming"), std::string::npos) << r.out;
  const auto index = read_json(dir / "index.json");
  ASSERT_EQ(index["attempts"].size(), 4u);
  std::set<std::uint64_t> seeds;
  std::set<std::string> files;
  for (const auto& a : index["attempts"]) {
    seeds.insert(a["seed"].get<std::uint64_t>());
    files.insert(a["file"].get<std::string>());
  }
  EXPECT_EQ(seeds.size(), 4u) << "no seed twice";
  EXPECT_EQ(files.size(), 4u) << "no file twice";
  EXPECT_EQ(bytes(dir / "episode_0.hdf5"), ep0) << "a finished episode is never touched again";
  EXPECT_EQ(bytes(dir / "episode_1.hdf5"), ep1);
  EXPECT_FALSE(fs::exists(dir / "episode_2.hdf5.partial"));
  EXPECT_NE(bytes(dir / "episode_2.hdf5"), ep1) << "the unlisted file was recorded again";
  // Asking for what is already there does nothing.
  r = run_avaloha(common + " --episodes 4");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(read_json(dir / "index.json")["attempts"].size(), 4u);

  // The dataset in an independent reader: keys, shapes, dtypes, and the attributes.
  const auto e = h5(dir / "episode_3.hdf5");
  const int ticks = e["attrs"]["num_ticks"].get<int>();
  EXPECT_GT(ticks, 100);
  EXPECT_EQ(e["datasets"]["observations/qpos"]["shape"], json::array({ticks, 21}));
  EXPECT_EQ(e["datasets"]["action"]["dtype"], "float32");
  EXPECT_EQ(e["datasets"]["observations/images/zed_cam_left"]["shape"],
            json::array({ticks, 48, 64, 3}));
  EXPECT_EQ(e["attrs"]["task"], "peg_insertion");
  EXPECT_EQ(e["attrs"]["stage"], 4);
  EXPECT_EQ(e["attrs"]["success"], 1);
}

TEST(Collect, ReplayReproducesTheRecordedStageAndExportsTheCameras) {
  const auto dir = scratch_path("replay");
  auto r = run_avaloha(
      "collect --task peg_insertion --episodes 1 --first-seed 7 --cameras 48x64 "
      "--out " +
      dir.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto ep = dir / "episode_0.hdf5";
  r = run_avaloha("replay --check --json --episode " + ep.string() + " --video " +
                  (dir / "v.mp4").string() + " --sheet " + (dir / "s.png").string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(j["recorded_stage"], 4);
  EXPECT_EQ(j["replay"]["final_stage"], 4);
  EXPECT_TRUE(j["replay"]["matches"].get<bool>());
  EXPECT_EQ(j["cameras"].size(), 6u);
  EXPECT_GT(fs::file_size(dir / "v.mp4"), 1000u);
  EXPECT_GT(fs::file_size(dir / "s.png"), 1000u);
  EXPECT_EQ(j["checksums"]["checked"].size(), 10u) << "qpos, qvel, all_qpos, action, six cameras";
  EXPECT_TRUE(j["checksums"]["without"].empty());

  // One value changed after recording (through h5py, which keeps the file valid): --check fails
  // on the checksum, naming the dataset, before replaying anything.
  const auto changed = dir / "changed.hdf5";
  fs::copy_file(ep, changed);
  ASSERT_EQ(run_command("/usr/bin/python3 -c \"import h5py; f = h5py.File('" + changed.string() +
                        "', 'r+'); f['action'][3, 0] += 2.0\"")
                .code,
            0);
  r = run_avaloha("replay --check --episode " + changed.string());
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("/action does not match its checksum"), std::string::npos) << r.out;
  // One bit flipped in a camera's chunk shape (width 64 -> 96: HDF5 would read past its
  // buffers on it): refused by name when the episode is opened. The episodes are in HDF5's
  // newest format (crash-safe SWMR writing needs it), whose layout message (version 4) gives
  // the rank + 1 dimensions, their byte width, then the dimensions: 5, 1, then 1 48 64 3 1; its
  // object headers carry checksums, so HDF5 itself now catches the flip (the reader's own
  // shape checks guard files in the older formats: fuzz_episode_reader).
  std::string file = bytes(ep);
  const char layout[] = {5, 1, 1, 48, 64, 3, 1};  // chunk 1x48x64x3 of 1-byte values
  const auto at = file.find(std::string(layout, sizeof layout));
  ASSERT_NE(at, std::string::npos);
  file[at + 4] = static_cast<char>(file[at + 4] ^ 0x20);
  std::ofstream(dir / "flipped.hdf5", std::ios::binary) << file;
  r = run_avaloha("replay --check --episode " + (dir / "flipped.hdf5").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("/observations/images/overhead_cam cannot be opened as a dataset (damaged "
                       "file"),
            std::string::npos)
      << r.out;
  EXPECT_EQ(r.out.find("HDF5-DIAG"), std::string::npos) << r.out;
  // Sizes and types against the file before anything is read (issue 29 item 9): an extent of 50
  // million rows the file does not hold (it was read as fill, for minutes to hours), and a
  // camera whose values are 25,601 bytes wide (a conversion that read past its buffers).
  struct Damage {
    const char* name;
    const char* python;
    const char* says;
    int code;  // 1: found by --check (qvel is not read to open); 2: found when opened
  };
  for (const Damage& dmg : {
           Damage{"rows", "f['observations/qvel'].resize(50_000_000, axis=0)",
                  "/observations/qvel claims 50000000 rows, more than the file holds", 1},
           Damage{"type",
                  "n = f['action'].shape[0]; del f['observations/images/overhead_cam']; "
                  "d = f.create_dataset('observations/images/overhead_cam', (n, 48, 64, 3), "
                  "dtype='V25601', chunks=(1, 48, 64, 3)); d.attrs['sha256'] = '0' * 64",
                  "has values of 25601 bytes", 2},
       }) {
    const auto damaged = dir / (std::string("damaged_") + dmg.name + ".hdf5");
    fs::copy_file(ep, damaged);
    ASSERT_EQ(run_command("/usr/bin/python3 -c \"import h5py; f = h5py.File('" + damaged.string() +
                          "', 'r+'); " + dmg.python + "\"")
                  .code,
              0)
        << dmg.name;
    const auto t0 = std::chrono::steady_clock::now();
    r = run_avaloha("replay --check --episode " + damaged.string());
    EXPECT_EQ(r.code, dmg.code) << dmg.name << ": " << r.out;
    EXPECT_NE(r.out.find(dmg.says), std::string::npos) << dmg.name << ": " << r.out;
    // Refused from the header, not after reading: well within a minute on any machine.
    EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(60)) << dmg.name;
  }
}

TEST(Collect, EpisodesKeepTheFullStateAndReRenderInTheTwoArmScene) {
  const auto dir = scratch_path("two");
  const auto r = run_avaloha(
      "collect --task slot_insertion --episodes 1 --first-seed 3 "
      "--cameras 48x64 --two-arm --out " +
      dir.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto three = h5(dir / "episode_0.hdf5");
  const int ticks = three["attrs"]["num_ticks"].get<int>();
  EXPECT_EQ(three["datasets"]["observations/all_qpos"]["shape"], json::array({ticks, 37}))
      << "23 arm and finger joints + 2 free objects";
  const auto two = h5(fs::path(dir.string() + "_2arms") / "episode_0.hdf5");
  EXPECT_EQ(two["attrs"]["num_ticks"], ticks);
  EXPECT_EQ(two["datasets"]["observations/qpos"]["shape"], json::array({ticks, 14}));
  EXPECT_EQ(two["datasets"]["action"]["shape"], json::array({ticks, 14}));
  EXPECT_EQ(two["attrs"]["camera_names"],
            json::array({"overhead_cam", "worms_eye_cam", "wrist_cam_left", "wrist_cam_right"}));
  EXPECT_EQ(two["sha256"]["observations/qpos"].get<std::string>().size(), 64u);
  // The digests the recorder stored are what an independent reader computes (h5py, hashlib).
  for (const char* d : {"observations/qpos", "action", "observations/all_qpos"})
    EXPECT_EQ(three["recorded_sha256"][d], three["sha256"][d]) << d;
  EXPECT_EQ(two["recorded_sha256"]["action"], two["sha256"]["action"]);
  EXPECT_EQ(two["attrs"]["stage"], 4);
  fs::remove_all(dir.string() + "_2arms");
}

TEST(Collect, BadInputIsNamed) {
  const auto dir = scratch_path("bad");
  auto r = run_avaloha("collect --task juggling --out " + dir.string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("juggling"), std::string::npos) << r.out;
  r = run_avaloha("collect --cameras 480by640 --out " + dir.string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--cameras '480by640'"), std::string::npos) << r.out;
  fs::create_directories(dir);
  std::ofstream(dir / "broken.hdf5") << "this is not an episode";
  r = run_avaloha("replay --episode " + (dir / "broken.hdf5").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("not an HDF5 file"), std::string::npos) << r.out;
  std::ofstream(dir / "index.json") << "{\"task\": \"slot_insertion\", \"cameras\": \"none\", "
                                       "\"attempts\": []}";
  r = run_avaloha("collect --task peg_insertion --cameras none --out " + dir.string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("use another --out"), std::string::npos) << r.out;
}

TEST(Collect, DaggerEpisodesSayWhoCommandedAndNeverShareAFolderWithDemonstrations) {
  const auto dir = scratch("dagger");
  // No policy: the robot holds, and the demonstrator takes over on every stall (1 s here).
  auto r = run_avaloha(
      "collect --dagger --stall-s 1 --task peg_insertion --episodes 1 "
      "--cameras none --json --out " +
      (dir / "d").string());
  ASSERT_EQ(r.code, 0) << r.out;
  const json index = read_json(dir / "d" / "index.json");
  EXPECT_EQ(index["collected_by"], "dagger:hold");
  ASSERT_EQ(index["attempts"].size(), 1u);
  const json& a = index["attempts"][0];
  EXPECT_TRUE(a["success"].get<bool>()) << a.dump();
  EXPECT_GE(a["dagger"]["takeovers"].get<int>(), 1) << a.dump();
  EXPECT_GT(a["dagger"]["expert_ticks"].get<int>(), 0) << a.dump();
  EXPECT_LT(a["dagger"]["expert_ticks"].get<int>(), a["ticks"].get<int>()) << "the driver's too";
  // Demonstrations into the DAgger folder, and DAgger into a folder of demonstrations: refused.
  r = run_avaloha("collect --task peg_insertion --episodes 2 --cameras none --out " +
                  (dir / "d").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("collected by dagger:hold"), std::string::npos) << r.out;
  // A checkpoint without --dagger, and one that is not there, are named.
  r = run_avaloha("collect --checkpoint " + (dir / "d").string() + " --out " +
                  (dir / "e").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--dagger"), std::string::npos) << r.out;
  r = run_avaloha("collect --dagger --checkpoint " + (dir / "nowhere").string() + " --out " +
                  (dir / "e").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("nowhere"), std::string::npos) << r.out;
}

// Behaviour cloning's arm of a DAgger comparison: demonstrations collected until they hold the
// ticks the demonstrator commanded in the DAgger folder, and not one episode more.
TEST(Collect, MatchedDemonstrationsReachTheDemonstratorsTicksOfADaggerFolderAndStopThere) {
  const auto dir = scratch("matched");
  auto r = run_avaloha(
      "collect --dagger --stall-s 1 --task peg_insertion --episodes 3 --first-seed 40 "
      "--cameras none --out " +
      (dir / "d").string());
  ASSERT_EQ(r.code, 0) << r.out;
  std::int64_t expert = 0;
  const json dagger = read_json(dir / "d" / "index.json");
  for (const auto& a : dagger["attempts"])
    if (a["success"].get<bool>()) expert += a["dagger"]["expert_ticks"].get<std::int64_t>();
  ASSERT_GT(expert, 0);
  r = run_avaloha(
      "collect --task peg_insertion --episodes 50 --cameras none --json --match-ticks " +
      (dir / "d").string() + " --out " + (dir / "m").string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto from = r.out.find('{'), to = r.out.rfind('}');
  ASSERT_NE(from, std::string::npos) << r.out;
  const json report = json::parse(r.out.substr(from, to - from + 1));
  EXPECT_EQ(report["target_ticks"], expert);
  const json index = read_json(dir / "m" / "index.json");
  std::int64_t kept = 0, last = 0;
  for (const auto& a : index["attempts"])
    if (a["success"].get<bool>()) {
      last = a["ticks"].get<std::int64_t>();
      kept += last;
    }
  EXPECT_EQ(report["ticks"], kept);
  EXPECT_GE(kept, expert) << "the demonstrations hold at least the demonstrator's ticks";
  EXPECT_LT(kept - last, expert) << "and stop at the episode that reaches them";
  EXPECT_LT(report["episodes"].get<int>(), 50) << "--episodes is a cap, not the aim";
  EXPECT_EQ(index["matched"]["ticks"], expert);
  // Run again: nothing more to collect. A cap below what the ticks need says what to raise.
  r = run_avaloha(
      "collect --task peg_insertion --episodes 50 --cameras none --json --match-ticks " +
      (dir / "d").string() + " --out " + (dir / "m").string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(read_json(dir / "m" / "index.json")["attempts"].size(), index["attempts"].size());
  ASSERT_GE(report["episodes"].get<int>(), 2) << "one demonstration holds fewer ticks";
  r = run_avaloha("collect --task peg_insertion --episodes 1 --cameras none --match-ticks " +
                  (dir / "d").string() + " --out " + (dir / "m2").string());
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("raise --episodes"), std::string::npos) << r.out;
  r = run_avaloha("collect --task peg_insertion --cameras none --match-ticks " +
                  (dir / "d").string() + " --match-ticks " + (dir / "d").string() + "/ --out " +
                  (dir / "m2").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("given twice"), std::string::npos) << r.out;
  // A folder without an index, and --match-ticks with --dagger, are named.
  fs::create_directories(dir / "empty");
  r = run_avaloha("collect --task peg_insertion --cameras none --match-ticks " +
                  (dir / "empty").string() + " --out " + (dir / "m3").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("has no index.json"), std::string::npos) << r.out;
  r = run_avaloha("collect --dagger --task peg_insertion --cameras none --match-ticks " +
                  (dir / "d").string() + " --out " + (dir / "m4").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("not with --dagger"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace avaloha::testing
