// The host loop over the three backends as a user runs them (`avaloha run`): the HIL path
// (firmware-sim with MuJoCo behind the servos, over ptys) against the in-process simulation,
// byte-identical episodes for the same seed, the HDF5 layout read back by h5py, Ctrl-C, and a
// port that vanishes mid-run (safe stop, black box, the episode kept).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>
#include <optional>
#include <sstream>
#include <thread>

#include "app/fwsim_process.hpp"
#include "hal/dxl_arm.hpp"
#include "host/controllers.hpp"
#include "host/episode_recorder.hpp"
#include "host/loop.hpp"
#include "support/count_allocations.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
constexpr double kTick = 2 * 3.14159265358979323846 / 4096;

std::string run_output(const std::string& cmd, int* code = nullptr) {
  std::string out;
  FILE* f = popen((cmd + " 2>&1").c_str(), "r");
  if (!f) return out;
  char buf[4096];
  while (fgets(buf, sizeof buf, f))
    out += buf;
  const int st = pclose(f);
  if (code) *code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return out;
}

json episode(const fs::path& file) {
  int code = 0;
  const auto out = run_output("/usr/bin/python3 " AVALOHA_CHECK_EPISODE " " + file.string(), &code);
  EXPECT_EQ(code, 0) << out;
  return code == 0 ? json::parse(out) : json{};
}

std::vector<std::vector<double>> read_csv(const fs::path& p) {
  std::ifstream in(p);
  std::string line;
  std::getline(in, line);  // header
  std::vector<std::vector<double>> rows;
  while (std::getline(in, line)) {
    std::vector<double> row;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');)
      row.push_back(std::stod(cell));
    rows.push_back(row);
  }
  return rows;
}

// A run config; `extra` is spliced into the JSON object.
fs::path config(const fs::path& dir, const std::string& name, const std::string& backend,
                const std::string& extra) {
  const auto p = dir / (name + ".json");
  std::ofstream(p) << "{\"backend\": \"" << backend << "\", \"task\": \"peg_insertion\", "
                   << "\"seed\": 4, \"out\": \"" << (dir / name).string() << "\"" << extra << "}";
  return p;
}

// Targets that move every joint of all three arms from the start pose, one row per tick.
fs::path actions(const fs::path& dir, const std::vector<double>& q0, int ticks) {
  const auto p = dir / "actions.csv";
  std::ofstream out(p);
  out.precision(17);
  for (int t = 0; t < ticks; ++t) {
    for (std::size_t k = 0; k < q0.size(); ++k) {
      const bool gripper = k == 6 || k == 13;
      const double v = gripper ? 0.5 + 0.4 * std::cos(0.1 * t)
                               : q0[k] + 0.15 * std::sin(0.08 * t + static_cast<double>(k));
      out << (k ? "," : "") << v;
    }
    out << "\n";
  }
  return p;
}

// The start pose (one tick of the in-process sim, the configs' seed), then actions() from it.
fs::path actions_from_start(const fs::path& dir, int ticks) {
  const auto r =
      run_avaloha("run --config " + config(dir, "start", "sim", ", \"ticks\": 1").string());
  EXPECT_EQ(r.code, 0) << r.out;
  const auto rows = read_csv(dir / "start" / "trajectory.csv");
  if (rows.empty() || rows[0].size() < 23) {
    ADD_FAILURE() << "no start pose in " << (dir / "start" / "trajectory.csv");
    return dir / "no_actions.csv";
  }
  return actions(dir, std::vector<double>(rows[0].begin() + 2, rows[0].begin() + 23), ticks);
}

TEST(Hil, MatchesTheInProcessPathWithinOneEncoderTick) {
  const auto dir = scratch("match");
  const auto acts = actions_from_start(dir, 60);
  const auto start = read_csv(dir / "start" / "trajectory.csv").at(0);  // tick, time, q...
  avaloha::testing::Run r;
  const std::string replay =
      ", \"controller\": {\"type\": \"replay\", \"actions\": \"" + acts.string() + "\"}";
  r = run_avaloha("run --config " + config(dir, "sim", "sim", replay).string());
  ASSERT_EQ(r.code, 0) << r.out;
  r = run_avaloha("run --json --config " + config(dir, "hil", "hil", replay).string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto report = json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(report["ticks"], 60);
  EXPECT_EQ(report["safety"]["stale_reads"], 0);
  EXPECT_EQ(report["firmware_sim"]["steps"], 60);
  EXPECT_EQ(report["firmware_sim"]["read_waits_missed"], 0);
  const auto a = read_csv(dir / "sim" / "trajectory.csv");
  const auto b = read_csv(dir / "hil" / "trajectory.csv");
  ASSERT_EQ(a.size(), 60u);
  ASSERT_EQ(b.size(), 60u);
  double worst = 0, moved = 0;
  for (std::size_t t = 0; t < a.size(); ++t) {
    for (int k = 0; k < 21; ++k) {
      // One encoder tick in joint units (a gripper is normalised by its stroke, open - close).
      const double tick = k == 6 ? kTick / 1.0504 : k == 13 ? kTick / 1.1244 : kTick;
      const double d = std::abs(a[t][2 + k] - b[t][2 + k]) / tick;
      worst = std::max(worst, d);
      moved = std::max(moved, std::abs(a[t][2 + k] - start[2 + k]));
      EXPECT_LE(d, 1.0) << "tick " << t << " joint " << k;
    }
  }
  EXPECT_GT(moved, 0.1) << "the replay must move the arms for the comparison to mean anything";
  std::cout << "HIL vs in-process: worst " << worst << " encoder ticks\n";
}

TEST(Hil, TheSameSeedGivesByteIdenticalEpisodes) {
  const auto dir = scratch("det");
  for (const char* name : {"a", "b"}) {
    const auto r =
        run_avaloha("run --config " + config(dir, name, "sim",
                                             ", \"ticks\": 80, \"record\": {\"episode\": \"" +
                                                 (dir / name / "ep.hdf5").string() + "\"}")
                                          .string());
    ASSERT_EQ(r.code, 0) << r.out;
  }
  const auto ea = episode(dir / "a" / "ep.hdf5"), eb = episode(dir / "b" / "ep.hdf5");
  for (const char* key : {"observations/qpos", "observations/qvel", "action"}) {
    ASSERT_TRUE(ea["sha256"].contains(key)) << key;
    EXPECT_EQ(ea["sha256"][key], eb["sha256"][key]) << key;
  }
  // And the HIL path is as deterministic as the in-process one.
  for (const char* name : {"hil_a", "hil_b"}) {
    const auto r =
        run_avaloha("run --config " + config(dir, name, "hil", ", \"ticks\": 40").string());
    ASSERT_EQ(r.code, 0) << r.out;
  }
  std::ifstream ha(dir / "hil_a" / "trajectory.csv"), hb(dir / "hil_b" / "trajectory.csv");
  const std::string ta((std::istreambuf_iterator<char>(ha)), {}),
      tb((std::istreambuf_iterator<char>(hb)), {});
  EXPECT_FALSE(ta.empty());
  EXPECT_EQ(ta, tb);
}

TEST(Hil, LockstepEpisodesAreByteIdenticalWithTheBusesInParallelOrOneAfterAnother) {
  const auto dir = scratch("parallel");
  const auto acts = actions_from_start(dir, 50);
  avaloha::testing::Run r;
  json reports[2];
  for (int parallel = 0; parallel < 2; ++parallel) {
    const std::string name = parallel ? "par" : "ser";
    const std::string extra =
        ", \"controller\": {\"type\": \"replay\", \"actions\": \"" + acts.string() +
        "\"}, \"parallel_buses\": " + (parallel ? "true" : "false") +
        ", \"record\": {\"episode\": \"" + (dir / name / "ep.hdf5").string() + "\"}";
    r = run_avaloha("run --json --config " + config(dir, name, "hil", extra).string());
    ASSERT_EQ(r.code, 0) << r.out;
    reports[parallel] = json::parse(r.out.substr(r.out.find('{')));
  }
  EXPECT_EQ(reports[0]["max_stale_ticks"], 10);  // 200 ms at 40 ms is 5: never fewer than 10
  EXPECT_EQ(reports[0]["bus_workers"], 0);
  EXPECT_EQ(reports[1]["bus_workers"], 3);  // left, right, middle: a port each
  for (const auto& rep : reports) {
    EXPECT_EQ(rep["ticks"], 50);
    EXPECT_EQ(rep["safety"]["stale_reads"], 0);
  }
  const auto es = episode(dir / "ser" / "ep.hdf5"), ep = episode(dir / "par" / "ep.hdf5");
  for (const char* key : {"observations/qpos", "observations/qvel", "action"}) {
    ASSERT_TRUE(es["sha256"].contains(key)) << key;
    EXPECT_EQ(es["sha256"][key], ep["sha256"][key]) << key;
  }
  std::ifstream ts(dir / "ser" / "trajectory.csv"), tp(dir / "par" / "trajectory.csv");
  const std::string a((std::istreambuf_iterator<char>(ts)), {}),
      b((std::istreambuf_iterator<char>(tp)), {});
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, b);
}

// firmware-sim may hold a lockstep read until its world has stepped (up to lockstep_timeout_ms):
// one reply in ten held 300 ms, longer than a busy machine's hiccups and than the margin the
// host once had (200 ms), is waited for, and the run repeats the undisturbed one bit for bit.
// Given that old margin, the same run goes on with stale states.
TEST(Hil, ALockstepReplyHeldLongerThanABusyMachinesHiccupIsWaitedForNotTakenAsStale) {
  const auto dir = scratch("late");
  const auto acts = actions_from_start(dir, 60);
  avaloha::testing::Run r;
  const std::string replay =
      ", \"controller\": {\"type\": \"replay\", \"actions\": \"" + acts.string() + "\"}";
  const std::string late = ", \"firmware_sim\": {\"faults\": [\"delay puppet_left 300 rate=0.1\"]}";
  json rep[3];
  const char* names[3] = {"on_time", "late", "late_short_margin"};
  const std::string extras[3] = {replay, replay + late, replay + late + ", \"bus_margin_ms\": 200"};
  for (int k = 0; k < 3; ++k) {
    r = run_avaloha("run --json --config " + config(dir, names[k], "hil", extras[k]).string());
    ASSERT_EQ(r.code, 0) << names[k] << ": " << r.out;
    rep[k] = json::parse(r.out.substr(r.out.find('{')));
    EXPECT_EQ(rep[k]["ticks"], 60) << names[k];
  }
  EXPECT_EQ(rep[0]["safety"]["stale_reads"], 0);
  EXPECT_EQ(rep[1]["safety"]["stale_reads"], 0) << "a held reply is waited for";
  EXPECT_GT(rep[2]["safety"]["stale_reads"], 0) << "the delay fired (a 200 ms margin gives up)";
  std::ifstream a(dir / "on_time" / "trajectory.csv"), b(dir / "late" / "trajectory.csv");
  const std::string ta((std::istreambuf_iterator<char>(a)), {}),
      tb((std::istreambuf_iterator<char>(b)), {});
  EXPECT_FALSE(ta.empty());
  EXPECT_EQ(ta, tb) << "the late run repeats the undisturbed one";
}

TEST(Hil, EpisodesHaveTheAlohaLayoutInH5py) {
  const auto dir = scratch("layout");
  const auto file = dir / "episode_0.hdf5";
  const auto cfg = config(dir, "rec", "sim",
                          ", \"ticks\": 12, \"cameras\": {\"render\": true, \"width\": 64, "
                          "\"height\": 48}, \"record\": {\"episode\": \"" +
                              file.string() + "\", \"compression\": 4}");
  auto r = run_avaloha("run --config " + cfg.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_FALSE(fs::exists(file.string() + ".partial"));
  const auto e = episode(file);
  for (const char* key : {"observations/qpos", "observations/qvel", "action"}) {
    EXPECT_EQ(e["datasets"][key]["shape"], json::array({12, 21})) << key;
    EXPECT_EQ(e["datasets"][key]["dtype"], "float32") << key;
  }
  const std::vector<std::string> cams = {"overhead_cam",    "worms_eye_cam", "wrist_cam_left",
                                         "wrist_cam_right", "zed_cam_left",  "zed_cam_right"};
  EXPECT_EQ(e["attrs"]["camera_names"], json(cams));
  for (const auto& c : cams) {
    const auto& d = e["datasets"]["observations/images/" + c];
    EXPECT_EQ(d["shape"], json::array({12, 48, 64, 3})) << c;
    EXPECT_EQ(d["dtype"], "uint8") << c;
    EXPECT_EQ(d["chunks"], json::array({1, 48, 64, 3})) << c;
    EXPECT_EQ(d["compression"], "gzip") << c;
    EXPECT_GT(d["last_frame_mean"].get<double>(), 5.0) << c << ": a rendered frame, not black";
  }
  EXPECT_EQ(e["attrs"]["sim"], true);
  EXPECT_EQ(e["attr_types"]["sim"], "bool_");
  EXPECT_EQ(e["attrs"]["fps"], 25.0);
  EXPECT_EQ(e["attrs"]["task"], "peg_insertion");
  EXPECT_EQ(e["attrs"]["seed"], 4);
  EXPECT_EQ(e["attrs"]["num_ticks"], 12);
  EXPECT_EQ(e["attrs"]["joint_names"].size(), 21u);
  EXPECT_NE(e["attrs"]["code_version"].get<std::string>().find("0.1.0"), std::string::npos);
  // A second run with the same name never overwrites the first.
  r = run_avaloha("run --config " + cfg.string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("never overwritten"), std::string::npos) << r.out;
  EXPECT_EQ(episode(file)["attrs"]["num_ticks"], 12);
}

TEST(Hil, CtrlCFinishesTheTickSavesTheEpisodeAndStops) {
  const auto dir = scratch("sigint");
  const auto file = dir / "ep.hdf5";
  const auto cfg =
      config(dir, "run", "hil",
             ", \"ticks\": 100000, \"record\": {\"episode\": \"" + file.string() + "\"}");
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string c = cfg.string();
    execl(AVALOHA_CLI_EXE, AVALOHA_CLI_EXE, "run", "--config", c.c_str(),
          static_cast<char*>(nullptr));
    _exit(127);
  }
  // Interrupted once it records: the episode's file has had a flush point beyond its header.
  const fs::path partial = file.string() + ".partial";
  std::uintmax_t first_size = 0;
  for (const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
       std::chrono::steady_clock::now() < deadline;) {
    std::error_code ec;
    const auto size = fs::file_size(partial, ec);
    if (!ec && first_size == 0) first_size = size;
    if (!ec && size > first_size) break;
    std::this_thread::yield();
  }
  kill(pid, SIGINT);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  const auto e = episode(file);
  EXPECT_EQ(e["attrs"]["stop"], "stop requested");
  EXPECT_GT(e["attrs"]["num_ticks"].get<int>(), 0);
  EXPECT_EQ(e["datasets"]["action"]["shape"][0], e["attrs"]["num_ticks"]);
  EXPECT_FALSE(fs::exists(file.string() + ".partial"));
}

TEST(Hil, ABadServoOrConfigIsRefusedBeforeAnythingMoves) {
  const auto dir = scratch("bad");
  auto r = run_avaloha(
      "run --config " +
      config(dir, "silent", "hil",
             ", \"ticks\": 5, \"firmware_sim\": {\"faults\": [\"silence puppet_right 7\"]}")
          .string());
  // Found when the loop starts (the bus is only met there), still bad input: exit 2.
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("could not start: arm right: right on "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ID 7 (wrist_angle)"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(dir / "silent" / "black_box.json")) << "nothing ran";
  r = run_avaloha(
      "run --config " +
      config(dir, "typo", "hil", ", \"ticks\": 5, \"firmware_sim\": {\"fault\": []}").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("unknown key 'fault'"), std::string::npos) << r.out;
  r = run_avaloha("run --config " + config(dir, "dxl", "dxl",
                                           ", \"ticks\": 5, \"arms\": [{\"name\": \"left\", "
                                           "\"port\": \"/dev/ttyDXL_nowhere\"}]")
                                        .string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("/dev/ttyDXL_nowhere"), std::string::npos) << r.out;
  r = run_avaloha(
      "run --config " +
      config(dir, "rt", "sim", ", \"ticks\": 5, \"realtime\": {\"mode\": \"sometimes\"}").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("realtime: 'mode' must be off, ignore or require"), std::string::npos)
      << r.out;
  // Lockstep steps the loop's period of the world: one that is not whole physics steps is
  // refused by firmware-sim, and its reason reaches the user in one line.
  r = run_avaloha("run --config " +
                  config(dir, "period", "hil", ", \"ticks\": 5, \"period_ms\": 5").string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("a tick of 5 ms (the loop's period) is not a whole number of the model's "
                       "2 ms physics steps"),
            std::string::npos)
      << r.out;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
}

TEST(Hil, TheStaleBoundIs200MsOfTicksAtAnyRateNeverFewerThanTen) {
  // At 200 Hz ten stale ticks would be 50 ms, a hiccup a 50 Hz loop rides out; the bound is a
  // time (the servos' Bus Watchdog), so 40 ticks there.
  const auto dir = scratch("stale_bound");
  const auto r = run_avaloha(
      "run --json --config " +
      config(dir, "fast", "hil",
             ", \"ticks\": 20, \"period_ms\": 5, \"firmware_sim\": {\"physics\": false}")
          .string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto report = json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(report["max_stale_ticks"], 40);
  EXPECT_EQ(report["period_ms"], 5.0);
}

TEST(Hil, ALockstepTickStepsTheLoopsPeriodOfTheWorld) {
  // Holding still, 40 ticks of 20 ms and 20 ticks of 40 ms are the same 400 physics steps with
  // the same controls: the arms must end where they end at the model's own period. Both
  // backends that step a world: firmware-sim's and the in-process simulation (which once kept
  // its 40 ms whatever period_ms said).
  for (const std::string backend : {"hil", "sim"}) {
    SCOPED_TRACE(backend);
    const auto dir = scratch("period_" + backend);
    for (const auto& [name, extra] : {std::pair{"p20", ", \"ticks\": 40, \"period_ms\": 20"},
                                      std::pair{"p40", ", \"ticks\": 20"}}) {
      const auto r = run_avaloha(
          "run --json --config " +
          config(dir, name, backend, std::string(extra) + ", \"controller\": {\"type\": \"hold\"}")
              .string());
      ASSERT_EQ(r.code, 0) << r.out;
    }
    const auto a = read_csv(dir / "p20" / "trajectory.csv"),
               b = read_csv(dir / "p40" / "trajectory.csv");
    ASSERT_EQ(a.size(), 40u);
    ASSERT_EQ(b.size(), 20u);
    // Row 2k at 20 ms and row k at 40 ms are the same world time, so the same state; and not
    // trivially: the arms sag while held, so row 2k at 40 ms (twice the time) is elsewhere.
    double later = 0;
    for (std::size_t k = 0; k < b.size(); ++k)
      for (int j = 0; j < 21; ++j) {
        EXPECT_EQ(a[2 * k][2 + j], b[k][2 + j]) << "row " << k << " joint " << j;
        if (2 * k < b.size()) later = std::max(later, std::abs(b[2 * k][2 + j] - b[k][2 + j]));
      }
    EXPECT_GT(later, 2 * kTick);
    // A period that is not whole physics steps is refused by name, before anything runs.
    const auto odd =
        run_avaloha("run --config " +
                    config(dir, "p5", backend,
                           ", \"ticks\": 4, \"period_ms\": 5, \"controller\": {\"type\": \"hold\"}")
                        .string());
    EXPECT_EQ(odd.code, 2) << odd.out;
    EXPECT_NE(odd.out.find("a tick of 5 ms (the loop's period) is not a whole number"),
              std::string::npos)
        << odd.out;
  }
}

TEST(Hil, ATelemetryLogIsNeverOverwrittenAndBraceNNumbersOnePerRun) {
  const auto dir = scratch("telemetry_n");
  auto run_with = [&](const std::string& name, const std::string& log) {
    return run_avaloha("run --config " +
                       config(dir, name, "hil",
                              ", \"ticks\": 5, \"telemetry\": {\"url\": \"memq://\", \"log\": \"" +
                                  (dir / log).string() + "\"}")
                           .string());
  };
  ASSERT_EQ(run_with("fixed", "fixed.lcmlog").code, 0);
  const auto size = fs::file_size(dir / "fixed.lcmlog");
  ASSERT_GT(size, 0u);
  // The same name again: refused before the loop starts, the first log as it was.
  const auto again = run_with("fixed", "fixed.lcmlog");
  EXPECT_EQ(again.code, 2) << again.out;
  EXPECT_NE(again.out.find("fixed.lcmlog already exists"), std::string::npos) << again.out;
  EXPECT_NE(again.out.find("{n}"), std::string::npos) << again.out;
  EXPECT_EQ(fs::file_size(dir / "fixed.lcmlog"), size);
  // {n}: each run its own log, the first free number.
  ASSERT_EQ(run_with("numbered", "t_{n}.lcmlog").code, 0);
  ASSERT_EQ(run_with("numbered", "t_{n}.lcmlog").code, 0);
  EXPECT_TRUE(fs::exists(dir / "t_0.lcmlog"));
  EXPECT_TRUE(fs::exists(dir / "t_1.lcmlog"));
  EXPECT_FALSE(fs::exists(dir / "t_2.lcmlog"));
}

TEST(Hil, TelemetryIsPublishedEveryTickAndItsLogPlaysInLcmLogplayer) {
  const auto dir = scratch("telemetry");
  const auto log = dir / "run.lcmlog";
  const auto r =
      run_avaloha("run --json --config " +
                  config(dir, "run", "hil",
                         ", \"ticks\": 30, \"telemetry\": {\"url\": \"memq://\", \"log\": \"" +
                             log.string() + "\"}")
                      .string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto report = json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(report["telemetry"]["published_ticks"], 30);
  EXPECT_EQ(report["telemetry"]["dropped_ticks"], 0);
  int code = 0;
  const auto played =
      run_output("lcm-logplayer -v --lcm-url=memq:// -s 1000 " + log.string(), &code);
  EXPECT_EQ(code, 0) << played;
  for (const char* ch : {"AVALOHA_JOINT_STATE", "AVALOHA_JOINT_COMMAND", "AVALOHA_TICK_TIMING"}) {
    std::size_t n = 0;
    for (std::size_t at = played.find(ch); at != std::string::npos; at = played.find(ch, at + 1))
      ++n;
    EXPECT_EQ(n, 30u) << ch << "\n" << played;
  }
}

TEST(Hil, UvcCamerasAreRecordedPerEyeAtTheirOwnSize) {
  const auto dir = scratch("uvc");
  const auto video = dir / "zed.avi";
  {
    cv::VideoWriter out(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30,
                        cv::Size(128, 36));
    ASSERT_TRUE(out.isOpened());
    for (int i = 0; i < 200; ++i)
      out.write(cv::Mat(36, 128, CV_8UC3, cv::Scalar(40, 80, 160)));
  }
  const auto file = dir / "ep.hdf5";
  const auto r = run_avaloha(
      "run --config " +
      config(dir, "run", "hil",
             ", \"ticks\": 100, \"cameras\": {\"devices\": [{\"name\": \"zed_cam\", "
             "\"device\": \"" +
                 video.string() +
                 "\", \"width\": 64, \"height\": 36, \"fps\": 200, \"stereo\": true}]}, "
                 "\"record\": {\"episode\": \"" +
                 file.string() + "\"}")
          .string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto e = episode(file);
  EXPECT_EQ(e["attrs"]["camera_names"], json::array({"zed_cam_left", "zed_cam_right"}));
  for (const char* cam : {"zed_cam_left", "zed_cam_right"}) {
    const auto& d = e["datasets"][std::string("observations/images/") + cam];
    EXPECT_EQ(d["shape"], json::array({100, 36, 64, 3})) << cam;
    // 100 ticks leave the capture thread time to deliver even on two busy cores.
    EXPECT_GT(d["last_frame_mean"].get<double>(), 40) << cam << ": frames arrived";
  }
  const auto bad =
      run_avaloha("run --config " +
                  config(dir, "bad", "hil",
                         ", \"ticks\": 2, \"cameras\": {\"devices\": [{\"name\": \"cam_high\", "
                         "\"device\": \"/dev/video_avaloha_none\"}]}")
                      .string());
  EXPECT_EQ(bad.code, 2) << bad.out;
  EXPECT_NE(bad.out.find("cam_high: cannot open /dev/video_avaloha_none"), std::string::npos)
      << bad.out;
}

// Calls `action` once, at tick `at`, from inside the loop; holds otherwise.
class ActAt final : public host::Controller {
 public:
  ActAt(std::int64_t at, std::function<void()> action) : at_(at), action_(std::move(action)) {}
  const char* name() const noexcept override { return "act_at"; }
  void start(const host::TickInput& first) override { hold_.start(first); }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    if (in.tick == at_) action_();
    return hold_.decide(in, out);
  }

 private:
  std::int64_t at_;
  std::function<void()> action_;
  host::HoldController hold_;
};

// firmware-sim with MuJoCo behind three arms' servos, and the host's Dynamixel arms on its ptys.
struct HilRig {
  explicit HilRig(const std::string& lockstep_ms)
      : links((fs::temp_directory_path() / ("avaloha_hil_links_" + std::to_string(::getpid())))
                  .string()) {
    auto p = app::FirmwareSimProcess::start(
        AVALOHA_FWSIM_EXE, {"--bus", "puppet_left=vx300s", "--bus", "puppet_right=vx300s", "--bus",
                            "puppet_middle=av7", "--physics", "peg_insertion",
                            "--lockstep-timeout-ms", lockstep_ms, "--link-dir", links});
    if (!p) {
      ADD_FAILURE() << p.error();
      return;
    }
    fw.emplace(std::move(p.value()));
    for (const auto& [arm, bus] :
         {std::pair{"left", "puppet_left"}, std::pair{"right", "puppet_right"},
          std::pair{"middle", "puppet_middle"}}) {
      hal::DxlArmConfig c;
      c.name = arm;
      // The stable link, as udev gives: a vanished pty's number is soon another test's, and a
      // reconnect by that number would take it.
      c.bus.path = links + "/ttyDXL_" + bus;
      // As the hil backend does: firmware-sim may hold a read for the lockstep timeout.
      c.bus.timing.margin = std::chrono::milliseconds(std::stoi(lockstep_ms) + 200);
      c.calibration = *hal::default_calibration(bus);
      arms.push_back(std::make_unique<hal::DxlArm>(c));
      ptrs.push_back(arms.back().get());
      for (int j = 0; j < arms.back()->joint_count(); ++j)
        names.push_back(std::string(arm) + "_" + std::string(arms.back()->joint_name(j)));
    }
  }
  std::string links;
  std::optional<app::FirmwareSimProcess> fw;
  std::vector<std::unique_ptr<hal::DxlArm>> arms;
  std::vector<hal::Arm*> ptrs;
  std::vector<std::string> names;
};

// Counts allocations between two ticks (from the sink, so the loop's start and end are outside).
class CountBetween final : public host::TickSink {
 public:
  CountBetween(std::int64_t from, std::int64_t to) : from_(from), to_(to) {}
  void on_tick(const host::TickRecord& r) noexcept override {
    if (r.tick == from_) counting_ = std::make_unique<CountAllocations>();
    if (r.tick == to_ && counting_) {
      allocations = counting_->allocations();
      counting_.reset();
      done = true;
    }
  }
  std::size_t allocations = 0;
  bool done = false;

 private:
  std::int64_t from_, to_;
  std::unique_ptr<CountAllocations> counting_;
};

TEST(Hil, TheDynamixelBackendAllocatesNothingInAThousandTicks) {
  HilRig rig("2000");
  ASSERT_TRUE(rig.fw);
  hal::SteppedClock clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.max_ticks = 1010;
  CountBetween count(5, 1005);
  host::Loop loop(lc, rig.ptrs, {}, clock, hold, &count);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  ASSERT_TRUE(count.done);
  EXPECT_EQ(count.allocations, 0u) << "three Dynamixel arms, read + guard + write, 1000 ticks";
  EXPECT_EQ(loop.safety().stale_reads, 0);
}

TEST(Hil, APortThatVanishesStopsSafelyWithTheBlackBoxAndTheEpisodeKept) {
  const auto dir = scratch("vanish");
  HilRig rig("50");
  ASSERT_TRUE(rig.fw);
  auto& fw = rig.fw;
  auto& ptrs = rig.ptrs;
  auto& names = rig.names;
  host::EpisodeInfo info;
  info.path = (dir / "ep.hdf5").string();
  info.task = "peg_insertion";
  info.backend = "hil";
  info.joint_names = names;
  host::EpisodeRecorder recorder(info);
  hal::SteppedClock clock;
  ActAt controller(20, [&] { fw->command("unplug puppet_left"); });
  host::LoopConfig lc;
  lc.max_ticks = 200;
  lc.max_stale_ticks = 10;
  lc.black_box_ticks = 16;
  host::Loop loop(lc, ptrs, {}, clock, controller, &recorder);
  EXPECT_EQ(loop.run(), host::StopReason::kArmFault);
  EXPECT_NE(loop.why().find("arm left: no fresh joint state for 11 ticks"), std::string::npos)
      << loop.why();
  // Every arm was left with torque off; the other two buses still answer and say so.
  for (const char* bus : {"puppet_right", "puppet_middle"}) {
    const auto st = json::parse(fw->command("status"));
    for (const auto& b : st["status"]) {
      if (b["name"] != bus) continue;
      for (const auto& s : b["servos"])
        EXPECT_FALSE(s["torque"].get<bool>()) << bus << " ID " << s["id"];
    }
  }
  const auto box = loop.black_box();
  ASSERT_EQ(box.size(), 16u);
  EXPECT_EQ(box.back().tick, 31);  // unplugged in tick 20; stale from 21; the 11th stops it
  EXPECT_EQ(box.back().read_status[0], hal::IoStatus::kStale);
  EXPECT_EQ(box.front().tick, 16);
  EXPECT_EQ(box.front().read_status[0], hal::IoStatus::kOk);
  EXPECT_EQ(box.back().read_status[1], hal::IoStatus::kOk);
  ASSERT_TRUE(recorder.finish()) << recorder.error();
  const auto e = episode(dir / "ep.hdf5");
  EXPECT_EQ(e["attrs"]["num_ticks"], 31);  // ticks 0..30: the stopping tick is not recorded
}

}  // namespace
}  // namespace avaloha::testing
