// The application layer called directly: run configs (strict reading, round trip), the robot
// description every backend follows, and sessions on the in-process simulation.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <tuple>

#include "app/dataset.hpp"
#include "app/run_config.hpp"
#include "app/scripted_episode.hpp"
#include "app/session.hpp"
#include "app/stage_table.hpp"
#include "hal/dxl_arm.hpp"
#include "host/controllers.hpp"
#include "protocol/arm_layout.hpp"
#include "protocol/robot_description.hpp"
#include "sim/robot.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string error_of(const json& j) {
  try {
    app::RunConfig::from_json(j, "cfg");
  } catch (const app::ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(RunConfig, AWrittenConfigReadsBackToTheSameConfig) {
  const json in = {
      {"backend", "hil"},
      {"task", "thread_needle"},
      {"seed", 7},
      {"ticks", 12},
      {"period_ms", 20},
      {"controller", {{"type", "look_at"}, {"points", {{0.1, 0.0, 0.2}}}, {"distance", 0.4}}},
      {"ik", {{"position_integral", 0.1}, {"forearm_roll_limit", 0.6}}},
      {"record", {{"episode", "e_{n}.hdf5"}, {"queue_ticks", 32}}},
      {"firmware_sim", {{"faults", {"drop puppet_left 1"}}, {"wire_timing", true}}},
      {"max_step_rad", 0.1},
      {"out", "somewhere"}};
  const app::RunConfig c = app::RunConfig::from_json(in, "in");
  EXPECT_EQ(c.task, "thread_needle");
  EXPECT_EQ(c.seed, 7u);
  EXPECT_EQ(c.controller.points.size(), 1u);
  EXPECT_EQ(c.firmware_sim.faults.at(0), "drop puppet_left 1");
  const json out = c.to_json();
  const app::RunConfig again = app::RunConfig::from_json(out, "out");
  EXPECT_EQ(again.to_json(), out);
  EXPECT_EQ(again.record.queue_ticks, 32);
  EXPECT_DOUBLE_EQ(again.ik.forearm_roll_limit, 0.6);
  EXPECT_TRUE(again.firmware_sim.wire_timing);
}

TEST(RunConfig, EveryMistakeIsNamedByItsKey) {
  EXPECT_NE(error_of({{"tick", 5}}).find("cfg: unknown key 'tick'"), std::string::npos);
  EXPECT_NE(error_of({{"ticks", 5}, {"controller", {{"type", "hold"}, {"arms", 1}}}})
                .find("cfg controller: unknown key 'arms'"),
            std::string::npos);
  EXPECT_NE(error_of({{"ticks", 5}, {"cameras", {{"devices", {{{"name", "z"}}}}}}})
                .find("cfg cameras.devices[0]: needs name and device"),
            std::string::npos);
  EXPECT_NE(error_of({{"ticks", -3}}).find("'ticks' must be a whole number in 0..1000000000"),
            std::string::npos);
  EXPECT_NE(error_of({{"ticks", 5}, {"max_stale_ticks", 1e12}}).find("'max_stale_ticks'"),
            std::string::npos);
  EXPECT_NE(error_of({{"ticks", 5}, {"period_ms", 0}}).find("'period_ms' must be a number in"),
            std::string::npos);
  EXPECT_NE(error_of({{"ticks", 0}}).find("a hold run needs ticks > 0"), std::string::npos);
  EXPECT_NE(error_of({{"backend", "dxl"}, {"ticks", 5}}).find("the dxl backend needs \"arms\""),
            std::string::npos);
  EXPECT_NE(error_of({{"ticks", 5}, {"controller", {{"type", "act"}}}}).find("checkpoint"),
            std::string::npos);
  EXPECT_EQ(error_of({{"ticks", 5}}), "");
}

TEST(RobotDescription, EveryBackendNamesTheJointsAsTheDescriptionDoes) {
  sim::SimRobotOptions so;
  so.render = false;
  sim::SimRobot robot(so);
  ASSERT_EQ(robot.arms().size(), protocol::simulated_arms().size());
  for (std::size_t a = 0; a < robot.arms().size(); ++a) {
    const auto& d = protocol::simulated_arms()[a];
    const hal::Arm& arm = *robot.arms()[a];
    EXPECT_EQ(arm.name(), d.name);
    ASSERT_EQ(arm.joint_count(), protocol::kDescribedJoints);
    // The bus backend's joint map for the same arm (its default calibration, its layout).
    const auto cal = hal::default_calibration(d.bus);
    ASSERT_TRUE(cal.has_value()) << d.bus;
    EXPECT_EQ(cal->layout, d.layout);
    const hal::JointMap map(*cal);
    ASSERT_EQ(map.size(), protocol::kDescribedJoints);
    for (int j = 0; j < arm.joint_count(); ++j) {
      EXPECT_EQ(arm.joint_name(j), d.joints[static_cast<std::size_t>(j)]);
      EXPECT_EQ(map.joint_name(j), d.joints[static_cast<std::size_t>(j)]) << d.name;
    }
  }
  for (const auto& d : protocol::arms()) {
    EXPECT_NE(protocol::find_layout(d.layout), nullptr) << d.layout;
    EXPECT_EQ(protocol::find_arm(d.bus), &d);
    EXPECT_EQ(protocol::find_arm(d.name), &d);
  }
  const auto names = robot.world().camera_names();
  ASSERT_EQ(names.size(), protocol::cameras().size());
  for (std::size_t c = 0; c < names.size(); ++c)
    EXPECT_EQ(names[c], protocol::cameras()[c].name);
}

TEST(Session, AHoldRunOnTheSimulationReportsAndWritesItsTrajectory) {
  const auto dir = scratch("hold");
  app::RunConfig c;
  c.ticks = 8;
  c.out = dir.string();
  app::Session s(c, "test");
  const app::RunReport r = s.run();
  EXPECT_TRUE(r.ok) << r.why;
  EXPECT_EQ(r.stop, host::StopReason::kTicksDone);
  EXPECT_EQ(r.ticks, 8);
  EXPECT_EQ(r.json["controller"], "hold");
  EXPECT_EQ(r.stages.size(), 8u);
  std::ifstream csv(r.trajectory);
  std::string header;
  std::getline(csv, header);
  EXPECT_NE(header.find(",q_left_waist,"), std::string::npos) << header;
  EXPECT_NE(header.find(",q_middle_wrist_1,"), std::string::npos) << header;
  EXPECT_TRUE(fs::exists(r.timing_file));
}

// Injects a render fault into the session's simulation before the loop starts.
class RenderFault final : public app::SessionHooks {
 public:
  explicit RenderFault(std::int64_t step) : step_(step) {}
  void wrap(app::Backend& b) override { b.sim->inject_render_fault_at(step_); }
  host::TickSink* sink() override { return nullptr; }
  void report(const host::Loop&, const std::string&, json&) override {}

 private:
  std::int64_t step_;
};

TEST(Session, ARenderErrorEndsTheRunAsAFaultWithItsReasonAndTheRecordingIsKept) {
  const auto dir = scratch("render_fault");
  app::RunConfig c;
  c.ticks = 20;
  c.cameras.render = true;
  c.cameras.width = 32;
  c.cameras.height = 32;
  c.out = dir.string();
  c.record.episode = (dir / "episode.hdf5").string();
  RenderFault fault(5);
  app::Session s(c, "test", &fault);
  const app::RunReport r = s.run();
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.stop, host::StopReason::kClockFailed);
  EXPECT_NE(r.why.find("rendering the cameras failed at step 5: injected render fault"),
            std::string::npos)
      << r.why;
  EXPECT_EQ(r.ticks, 5);
  // The fault is on the record: the black box and the episode up to the failed step.
  EXPECT_TRUE(fs::exists(r.black_box)) << r.black_box;
  EXPECT_EQ(r.recorded_ticks, 5);
  EXPECT_FALSE(r.episode_path.empty()) << r.episode_error;
}

TEST(Session, AControllerThisProgramLacksIsRefusedByName) {
  app::RunConfig c;
  c.ticks = 3;
  c.controller.type = app::ControllerType::kAct;
  c.controller.checkpoint = "/nowhere";
  c.out.clear();
  ASSERT_FALSE(app::has_controller(app::ControllerType::kAct));  // this test links no libtorch
  try {
    app::Session s(c, "cfg");
    FAIL() << "an act session was built without the act controller";
  } catch (const app::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("controller.type act is not in this program"),
              std::string::npos)
        << e.what();
  }
}

TEST(Session, TheWaveControllerStartsFromThePresentPoseAndMovesEveryJoint) {
  app::RunConfig c;
  c.ticks = 30;
  c.controller.type = app::ControllerType::kWave;
  c.controller.amplitude = 0.05;
  c.controller.frequency_hz = 1.0;
  c.out = scratch("wave").string();
  app::Session s(c, "test");
  const app::RunReport r = s.run();
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_EQ(r.json["safety"]["step_clips"], 0);  // no jump at the start
  std::ifstream csv(r.trajectory);
  std::string line;
  std::getline(csv, line);
  std::vector<std::vector<double>> rows;
  while (std::getline(csv, line)) {
    std::vector<double> v;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ','))
      v.push_back(std::stod(cell));
    rows.push_back(v);
  }
  ASSERT_EQ(rows.size(), 30u);
  const std::size_t joints = 21, cmd = 2 + joints;
  for (std::size_t j = 0; j < joints; ++j) {
    EXPECT_NEAR(rows[0][cmd + j], rows[0][2 + j], 1e-9) << "joint " << j;  // tick 0: present
    // The grippers start fully open, where the guard holds a wave that goes further.
    if (j == 6 || j == 13) continue;
    EXPECT_GT(std::abs(rows[10][cmd + j] - rows[0][cmd + j]), 1e-3) << "joint " << j;
  }
}

TEST(Session, AWallPacedSimulationStepsAsLockstepDoesAndTakesAtLeastItsSimulatedTime) {
  // What `avaloha teleop --browser` runs: the same fixed steps, only held to the wall clock.
  auto run = [](bool paced, const std::string& name) {
    app::RunConfig c;
    c.ticks = 25;  // 1 s simulated
    c.controller.type = app::ControllerType::kWave;
    c.controller.amplitude = 0.05;
    c.wall_paced = paced;
    c.out = scratch(name).string();
    app::Session s(c, "test");
    const auto t0 = std::chrono::steady_clock::now();
    app::RunReport r = s.run();
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::ifstream f(r.trajectory);
    std::stringstream text;
    text << f.rdbuf();
    return std::make_tuple(r.ok, wall, text.str());
  };
  const auto [ok_a, wall_a, lockstep] = run(false, "lockstep");
  const auto [ok_b, wall_b, paced] = run(true, "paced");
  ASSERT_TRUE(ok_a && ok_b);
  EXPECT_EQ(paced, lockstep);  // bit for bit: the clock only waits
  // A lower bound only (a busy machine makes it longer, never shorter): 24 periods of 40 ms.
  EXPECT_GE(wall_b, 0.96 - 1e-3);
  (void)wall_a;
}

TEST(Session, AScriptedDemonstrationIsTheSameEveryTimeAndReachesItsStage) {
  app::EpisodeRequest req;
  req.task = "slot_insertion";
  req.seed = 3;
  const app::EpisodeResult a = app::run_scripted_episode(req);
  const app::EpisodeResult b = app::run_scripted_episode(req);
  EXPECT_TRUE(a.completed);
  EXPECT_TRUE(a.success) << "stage " << a.final_stage << " of " << a.max_stage;
  EXPECT_EQ(a.stages, b.stages);
  ASSERT_EQ(a.objects_end.size(), b.objects_end.size());
  for (std::size_t i = 0; i < a.objects_end.size(); ++i)
    EXPECT_EQ(a.objects_end[i].second, b.objects_end[i].second) << a.objects_end[i].first;
  EXPECT_EQ(a.joint_names.at(20), "middle_wrist_3");
}

TEST(Session, ADemonstrationNeedsTheSimBackend) {
  app::RunConfig c;
  c.backend = app::BackendKind::kHil;
  c.controller.type = app::ControllerType::kScripted;
  EXPECT_THROW(c.validate("cfg"), app::ConfigError);
}

TEST(StageTable, EachRolloutCountsTowardEveryStageUpToItsBestAndTheBestCheckpointIsNamed) {
  const sim::TaskInfo* task = sim::find_task("peg_insertion");
  ASSERT_NE(task, nullptr);
  ASSERT_GE(task->max_stage, 3);
  std::vector<app::EvalRollout> rows(8);
  const int best[] = {0, 1, 3, 2, /* checkpoint 1: */ 3, 3, 1, 0};
  for (std::size_t i = 0; i < rows.size(); ++i) {
    rows[i].checkpoint = i / 4;
    rows[i].best_stage = best[i];
    rows[i].seed = 1000 + i % 4;
  }
  const auto t = app::tabulate_stages(*task, {"a", "b"}, rows, 4);
  ASSERT_EQ(t.percent.size(), 2u);
  EXPECT_DOUBLE_EQ(t.percent[0][0], 75.0);  // 3 of 4 reached stage 1
  EXPECT_DOUBLE_EQ(t.percent[0][1], 50.0);
  EXPECT_DOUBLE_EQ(t.percent[0][2], 25.0);
  EXPECT_DOUBLE_EQ(t.percent[1][2], 50.0);
  EXPECT_EQ(t.best, 1u);  // more episodes reached the last stage
  EXPECT_NE(t.markdown().find("| b (best) |"), std::string::npos) << t.markdown();
  EXPECT_NE(t.csv().find("a,75,50,25"), std::string::npos) << t.csv();
  rows[0].checkpoint = 5;
  EXPECT_THROW(app::tabulate_stages(*task, {"a", "b"}, rows, 4), app::ConfigError);
}

TEST(StageTable, ARolloutRecordReadsBackAndATrainingSeedIsRefused) {
  app::EvalRollout r;
  r.seed = 1003;
  r.checkpoint = 1;
  r.best_stage = 2;
  r.stop = "ticks_done";
  r.inference_ms_mean = 4.5;
  r.video = "x.mp4";
  const auto back = app::eval_rollout_from_json(app::to_json(r));
  EXPECT_EQ(back.seed, 1003u);
  EXPECT_EQ(back.checkpoint, 1u);
  EXPECT_EQ(back.best_stage, 2);
  EXPECT_EQ(back.video, "x.mp4");
  EXPECT_THROW(app::eval_rollout_from_json({{"seed", 1}}), app::ConfigError);
  const auto dir = scratch("seeds");
  std::ofstream(dir / "index.json") << R"({"attempts": [{"seed": 0}, {"seed": 7}]})";
  EXPECT_NO_THROW(app::check_eval_seeds(dir.string(), 8, 20));
  try {
    app::check_eval_seeds(dir.string(), 5, 5);
    ADD_FAILURE() << "seed 7 was a training seed";
  } catch (const app::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("seed 7 was a training seed"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("start past 7"), std::string::npos);
  }
  EXPECT_THROW(app::check_eval_seeds((dir / "none").string(), 0, 1), app::ConfigError);
  // A damaged index: the file, the attempt and the key are named.
  std::ofstream(dir / "index.json") << R"({"attempts": [{"seed": 0}, {"seed": -1}]})";
  try {
    app::check_eval_seeds(dir.string(), 8, 20);
    ADD_FAILURE() << "seed -1 was read";
  } catch (const app::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(
                  "index.json attempts[1]: 'seed' must be a whole number in 0..9223372036854775807 "
                  "(got -1)"),
              std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}

TEST(Dataset, ASecondCollectionOfTheSameFolderIsRefusedByNameAndTouchesNothing) {
  const auto dir = scratch("lock");
  // Another collection holds the folder (as `avaloha collect` does for its whole run) and is
  // writing its episode.
  const int other = ::open((dir / ".collect.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  ASSERT_GE(other, 0);
  ASSERT_EQ(::flock(other, LOCK_EX | LOCK_NB), 0);
  ASSERT_EQ(::pwrite(other, "4242", 4, 0), 4);
  std::ofstream(dir / "episode_0.hdf5.partial") << "the other run's episode, half written";
  app::CollectRequest q;
  q.task = "peg_insertion";
  q.episodes = 1;
  q.cameras = "none";
  q.out = dir.string();
  try {
    app::collect_dataset(q);
    ADD_FAILURE() << "the second collection ran";
  } catch (const app::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("being collected by another avaloha collect (pid 4242)"),
              std::string::npos)
        << e.what();
  }
  EXPECT_TRUE(fs::exists(dir / "episode_0.hdf5.partial"));
  EXPECT_FALSE(fs::exists(dir / "index.json"));
  // Once the other one is gone (closed, or killed: the kernel drops the lock), this one runs and
  // clears what the interrupted one left.
  ::close(other);
  const auto r = app::collect_dataset(q);
  EXPECT_EQ(r.kept, 1);
  EXPECT_FALSE(fs::exists(dir / "episode_0.hdf5.partial"));
  EXPECT_TRUE(fs::exists(dir / "episode_0.hdf5"));
  fs::remove_all(dir);
}

// An index.json that is not what collect writes stops a resume by name (file, attempt, key),
// before anything in the folder is touched; nlohmann's "type must be ..." never reaches a user.
TEST(Dataset, ADamagedIndexIsRefusedNamingTheAttemptAndTheKey) {
  const auto dir = scratch("bad_index");
  app::CollectRequest q;
  q.task = "peg_insertion";
  q.episodes = 1;
  q.cameras = "none";
  q.out = dir.string();
  struct Case {
    std::string text, says;
  };
  const std::string head = R"({"task": "peg_insertion", "cameras": "none", "attempts": )";
  for (const Case& c : {
           Case{head + R"([{"seed": 0, "file": null, "success": 1}]})",
                "attempts[0]: 'success' must be true or false (got 1)"},
           Case{head + R"([{"seed": 1.5, "file": null, "success": false}]})",
                "attempts[0]: 'seed' must be a whole number"},
           Case{head + R"([{"seed": 0, "file": 3, "success": false}]})",
                "attempts[0]: 'file' must be a string (got 3)"},
           Case{head + R"([{"file": null, "success": false}]})", "attempts[0]: no \"seed\""},
           Case{head + R"("none"})", "must be an object with \"attempts\""},
           Case{R"({"attempts": [], "task": 4})", "'task' must be a string (got 4)"},
           Case{"{\"attempts\": [", "is not valid JSON: parse error"},
       }) {
    std::ofstream(dir / "index.json") << c.text;
    std::ofstream(dir / "episode_7.hdf5.partial") << "left by an interrupted run";
    try {
      app::collect_dataset(q);
      ADD_FAILURE() << "accepted: " << c.text;
    } catch (const app::ConfigError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("index.json"), std::string::npos) << what;
      EXPECT_NE(what.find(c.says), std::string::npos) << what;
      EXPECT_EQ(what.find("type must be"), std::string::npos) << what;
    }
    EXPECT_TRUE(fs::exists(dir / "episode_7.hdf5.partial")) << "nothing touched: " << c.text;
  }
  fs::remove_all(dir);
}

TEST(Dataset, CameraSizesAreHeightByWidthOrNone) {
  EXPECT_EQ(app::parse_camera_size("480x640"), std::make_pair(480, 640));
  EXPECT_EQ(app::parse_camera_size("none"), std::make_pair(0, 0));
  for (const char* bad : {"480", "480x", "x640", "480x640x3", "48ox640", "8x8", "4000x4000"})
    EXPECT_THROW(app::parse_camera_size(bad), app::ConfigError) << bad;
}

TEST(Session, ARunNeverLeavesTheLastRunsReportAsIfItWereItsOwn) {
  const auto dir = scratch("stale_timing");
  std::ofstream(dir / "timing.json") << R"({"ticks": 999, "stop": "the last run"})";
  app::RunConfig c;
  c.backend = app::BackendKind::kSim;
  c.task = "peg_insertion";
  c.ticks = 2;
  c.out = dir.string();
  app::Session session(c, "stale");
  EXPECT_FALSE(fs::exists(dir / "timing.json")) << "gone before this run can die";
  const auto r = session.run();
  std::ifstream in(dir / "timing.json");
  ASSERT_TRUE(in);
  EXPECT_EQ(nlohmann::json::parse(in)["ticks"], r.ticks);
  fs::remove_all(dir);
}

TEST(Session, AnArmIsRefusedAnotherArmsCalibrationOrPortByName) {
  const auto dir = scratch("identity");
  std::ofstream(dir / "av.json") << R"({"layout": "av7", "arm": "puppet_middle"})";
  auto message = [&](const std::string& port, const std::string& calibration) {
    app::RunConfig c;
    c.backend = app::BackendKind::kDxl;
    c.ticks = 10;
    app::DxlArmConfig a;
    a.name = "left";
    a.bus = "puppet_left";
    a.port = port;
    a.calibration = calibration;
    c.arms.push_back(a);
    c.out.clear();
    try {
      app::Session s(c, "run.json");
    } catch (const app::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  auto m = message("/dev/null", (dir / "av.json").string());
  EXPECT_NE(m.find("is the calibration of puppet_middle, not of puppet_left"), std::string::npos)
      << m;
  std::ofstream(dir / "av_noarm.json") << R"({"layout": "av7"})";
  m = message("/dev/null", (dir / "av_noarm.json").string());
  EXPECT_NE(m.find("is for the av7 layout; puppet_left (arm left) is vx300s"), std::string::npos)
      << m;
  m = message("/dev/ttyDXL_puppet_right", "");
  EXPECT_NE(m.find("port /dev/ttyDXL_puppet_right is the bus of puppet_right, not puppet_left"),
            std::string::npos)
      << m;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace avaloha::testing
