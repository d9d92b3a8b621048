// The Dynamixel arm backend: the joint <-> tick map and calibration files, then a whole arm over
// a firmware-sim pty: lifecycle, motion, faults (missing servo, wrong model, alert, corrupt reply,
// vanished port) and no allocation in 1000 ticks.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "hal/dxl_arm.hpp"
#include "protocol/control_table.hpp"
#include "protocol/units.hpp"
#include "support/count_allocations.hpp"
#include "support/fwsim_fixture.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
constexpr double kTick = 2 * protocol::kPi / 4096;

hal::ArmCalibration puppet_left() {
  return *hal::default_calibration("puppet_left");
}

TEST(JointMap, FollowsTheLayoutOrderWithShadowsLeftOut) {
  const hal::JointMap vx(puppet_left());
  ASSERT_EQ(vx.size(), 7);
  const std::uint8_t ids[] = {1, 2, 4, 6, 7, 8, 9};
  for (int j = 0; j < 7; ++j)
    EXPECT_EQ(vx.id(j), ids[j]);
  EXPECT_TRUE(vx.is_gripper(6));
  const hal::JointMap av(*hal::default_calibration("puppet_middle"));
  ASSERT_EQ(av.size(), 7);
  EXPECT_EQ(av.joint_name(6), "wrist_3");  // the former gripper servo is the pan joint
  EXPECT_EQ(av.id(6), 9);
  for (int j = 0; j < 7; ++j)
    EXPECT_FALSE(av.is_gripper(j));
}

TEST(JointMap, OffsetsDirectionsAndTheGripperRoundTrip) {
  auto cal = puppet_left();
  cal.joints.push_back({"elbow", {0.25, -1, {}, {}}});
  const hal::JointMap m(cal);
  // Centre tick = the offset; one tick up = one tick of angle the other way.
  EXPECT_DOUBLE_EQ(m.to_joint(2, 2048), 0.25);
  EXPECT_NEAR(m.to_joint(2, 2049), 0.25 - kTick, 1e-12);
  EXPECT_EQ(m.to_ticks(2, 0.25 - 10 * kTick), 2058);
  for (double q : {-0.5, 0.0, 0.3, 1.0})
    EXPECT_NEAR(m.to_joint(2, m.to_ticks(2, q)), q, kTick / 2 + 1e-12);
  // Gripper: the facts' constants, 0 closed .. 1 open.
  const double open = 0.05982525274157524, close = -0.99055535531044006;
  EXPECT_EQ(m.to_ticks(6, 1.0), protocol::rad_to_position(open));
  EXPECT_EQ(m.to_ticks(6, 0.0), protocol::rad_to_position(close));
  EXPECT_NEAR(m.to_joint(6, protocol::rad_to_position(open)), 1.0, kTick / (open - close));
  double lo = 0, hi = 0;
  m.limits(6, lo, hi);
  EXPECT_EQ(lo, 0.0);
  EXPECT_EQ(hi, 1.0);
  // Shoulder: the servo limits 841..2867 become the joint range; beyond it the ticks clamp.
  m.limits(1, lo, hi);
  EXPECT_NEAR(lo, (841 - 2048) * kTick, 1e-12);
  EXPECT_NEAR(hi, (2867 - 2048) * kTick, 1e-12);
  EXPECT_EQ(m.to_ticks(1, 10.0), 2867);
  EXPECT_EQ(m.to_ticks(1, -10.0), 841);
}

TEST(Calibration, TheLargestLegalOffsetsMapEveryTickBackToItself) {
  // Offsets at the edge of what is accepted, both directions: what is read is what is written
  // back, tick for tick, so holding where the arm is never moves it.
  for (const double offset : {3.14159, -3.14159, 2.5}) {
    for (const int direction : {1, -1}) {
      auto cal = *hal::default_calibration("puppet_middle");
      for (const char* joint : {"waist", "elbow", "wrist_3"})
        cal.joints.push_back({joint, {offset, direction, {}, {}}});
      const hal::JointMap map(cal);
      for (int j = 0; j < map.size(); ++j)
        for (std::int32_t t = map.min_ticks(j); t <= map.max_ticks(j); ++t)
          ASSERT_EQ(map.to_ticks(j, map.to_joint(j, t)), t)
              << "joint " << j << " offset " << offset << " direction " << direction;
    }
  }
}

TEST(Calibration, FilesRoundTripAndBadOnesSayWhatIsWrong) {
  const auto dir = fs::path(::testing::TempDir()) / ("avaloha_cal_" + std::to_string(getpid()));
  fs::create_directories(dir);
  auto cal = puppet_left();
  cal.joints.push_back({"waist", {0.1, -1, {}, {}}});
  cal.joints.push_back({"wrist_rotate", {0.0, 1, 1000, 3000}});  // narrowed at bring-up
  const auto good = dir / "good.json";
  std::ofstream(good) << hal::calibration_json(cal);
  const auto back = hal::load_calibration(good.string());
  EXPECT_EQ(back.layout, "vx300s");
  ASSERT_EQ(back.joints.size(), 2u);
  EXPECT_EQ(back.joints[0].second.direction, -1);
  EXPECT_EQ(back.joints[1].second.max_position, 3000);
  // The narrowed limits bound the joint range and every commanded tick.
  const hal::JointMap map(back);
  double lo = 0, hi = 0;
  map.limits(5, lo, hi);
  EXPECT_NEAR(lo, (1000 - 2048) * protocol::kRadPerTick, 1e-12);
  EXPECT_NEAR(hi, (3000 - 2048) * protocol::kRadPerTick, 1e-12);
  EXPECT_EQ(map.to_ticks(5, 3.0), 3000);
  EXPECT_EQ(map.to_ticks(5, -3.0), 1000);
  ASSERT_TRUE(back.gripper);
  EXPECT_DOUBLE_EQ(back.gripper->open, cal.gripper->open);

  struct Case {
    std::string text, says;
  };
  for (const Case& c : {
           Case{"{not json", "not valid JSON"},
           Case{"{}", "needs \"layout\""},
           Case{R"({"layout": "vx301"})", "unknown arm layout 'vx301'"},
           Case{R"({"layout": "vx300s"})", "give its open and close angles"},
           Case{R"({"layout": "av7", "joints": {"elbw": {"offset": 0}}})", "no joint 'elbw'"},
           Case{R"({"layout": "av7", "joints": {"elbow": {"direction": 2}}})",
                "direction must be 1 or -1"},
           Case{R"({"layout": "av7", "joints": {"elbow": {"offset": "x"}}})", "offset must be"},
           Case{R"({"layout": "av7", "colour": 1})", "unknown field \"colour\""},
           Case{R"({"layout": "av7", "joints": {"wrist_1": {"min_position": 500}}})",
                "must lie inside the layout's 830..3504"},
           Case{R"({"layout": "av7", "joints": {"wrist_2": {"max_position": 5000}}})",
                "servo tick 0..4095"},
           Case{R"({"layout": "av7", "joints": {"wrist_2": {"min": 5}}})", "unknown field \"min\""},
           // Offsets past the servo's one turn: 1e17 loses the tick in rounding (the waist
           // swung 100 degrees at start), 3e15 14 degrees, 4 rad is simply not a zero.
           Case{R"({"layout": "av7", "joints": {"waist": {"offset": 1e17}}})",
                "outside the servo's turn"},
           Case{R"({"layout": "av7", "joints": {"waist": {"offset": -3e15}}})",
                "outside the servo's turn"},
           Case{R"({"layout": "av7", "joints": {"elbow": {"offset": 4.0}}})",
                "outside the servo's turn"},
           Case{R"({"layout": "vx300s", "gripper": {"open": 5.0, "close": -1.0}})",
                "gripper open angle 5.000000 rad is outside the servo's limits"},
           Case{R"({"layout": "vx300s", "gripper": {"open": 0.2, "close": -1e300}})",
                "gripper close angle"},
           Case{R"({"layout": "vx300s", "gripper": {"open": 0.2, "close": 0.19}})",
                "at least 0.050000 rad apart"},
       }) {
    const auto f = dir / "bad.json";
    std::ofstream(f) << c.text;
    try {
      hal::load_calibration(f.string());
      ADD_FAILURE() << "accepted: " << c.text;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.json"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(hal::load_calibration((dir / "missing.json").string()), std::runtime_error);
  try {
    hal::load_calibration(dir.string());
    ADD_FAILURE() << "a folder was taken as a calibration";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()),
              "calibration file " + dir.string() + " is a folder, not a file");
  }
  EXPECT_FALSE(hal::default_calibration("puppet_top"));
}

class ArmOverPty : public ::testing::Test {
 protected:
  void start(const std::vector<std::string>& extra = {}, const std::string& layout = "vx300s") {
    std::vector<std::string> args = {"--bus", "arm=" + layout};
    args.insert(args.end(), extra.begin(), extra.end());
    sim = start_fwsim(args);
    ASSERT_TRUE(sim);
    hal::DxlArmConfig c;
    c.name = "left";
    c.bus.path = sim->pty("arm");
    for (std::size_t i = 0; i + 1 < extra.size(); ++i)
      if (extra[i] == "--link-dir") c.bus.path = extra[i + 1] + "/ttyDXL_arm";  // as udev names it
    c.bus.timing.margin = 200ms;  // sanitized builds on two busy cores (as open_bus)
    c.calibration = puppet_left();
    c.bus_watchdog_ms = watchdog_ms;
    arm = std::make_unique<hal::DxlArm>(c);
  }
  nlohmann::json servo(int id) {
    const auto st = nlohmann::json::parse(sim->command("status"));
    for (const auto& s : st["status"][0]["servos"])
      if (s["id"] == id) return s;
    return {};
  }
  // Waits on firmware-sim's status replies (its stdin, not the bus: a bus read would feed the
  // watchdog) until `pred` holds; each turn is one answered request, the bound is generous.
  template <class Pred>
  bool wait_for_servo(int id, Pred pred) {
    const auto deadline = std::chrono::steady_clock::now() + 20s;
    while (std::chrono::steady_clock::now() < deadline)
      if (pred(servo(id))) return true;
    return false;
  }
  std::unique_ptr<app::FirmwareSimProcess> sim;
  std::unique_ptr<hal::DxlArm> arm;
  hal::JointState state;
  int watchdog_ms = 200;
};

TEST_F(ArmOverPty, ASilentHostLeavesTheArmStoppedByItsServosWithinTheWatchdogTime) {
  watchdog_ms = 100;
  start();
  ASSERT_TRUE(arm->configure()) << arm->why();
  ASSERT_TRUE(arm->activate()) << arm->why();
  EXPECT_EQ(servo(1)["bus_watchdog"], 0) << "armed with the first command, not before";
  // One command toward a far waist angle, then the host falls silent (as when it is killed).
  const std::array<double, 7> far = {2.5, 0, 0, 0, 0, 0, 0.5};
  // Taken before the write: the servo cannot hear the command earlier, so the trip cannot come
  // less than the watchdog time after this, however the test thread is scheduled.
  const auto sent = std::chrono::steady_clock::now();
  ASSERT_EQ(arm->write(far), hal::IoStatus::kOk);
  const int target = protocol::rad_to_position(2.5);
  ASSERT_TRUE(wait_for_servo(1, [](const nlohmann::json& s) { return s["bus_watchdog"] == -1; }))
      << "the watchdog never tripped: " << servo(1).dump();
  EXPECT_GE(std::chrono::steady_clock::now() - sent, 100ms) << "not before its time";
  const int stopped = servo(1)["position"];
  EXPECT_GT(std::abs(target - stopped), 1000) << "it stopped on its way, far from the goal";
  EXPECT_TRUE(servo(1)["torque"].get<bool>()) << "stopped and holding, not limp";
  // It holds there: the trip set its goal to where it stopped.
  EXPECT_NEAR(servo(1)["goal"].get<int>(), stopped, 2);
  // Goals are locked until the watchdog is cleared; the next activation clears and re-arms it.
  // (A sync write has no reply: the read after it is answered only once the write was handled.)
  ASSERT_EQ(arm->write(far), hal::IoStatus::kOk);
  ASSERT_NE(arm->read(state), hal::IoStatus::kFault);
  EXPECT_NEAR(servo(1)["goal"].get<int>(), stopped, 2);
  ASSERT_TRUE(arm->deactivate()) << arm->why();
  EXPECT_EQ(servo(1)["bus_watchdog"], 0) << "a normal stop disarms it";
  EXPECT_FALSE(servo(1)["torque"].get<bool>());
  // Activated again, it is armed again by the first command (a trip that nobody cleared, as a
  // killed host leaves, is cleared by activation: DxlRun.AKilledRunLeaves... in test_dxl_cli).
  ASSERT_TRUE(arm->activate()) << arm->why();
  ASSERT_EQ(arm->write(far), hal::IoStatus::kOk);
  ASSERT_NE(arm->read(state), hal::IoStatus::kFault);
  const int armed = servo(1)["bus_watchdog"];
  EXPECT_TRUE(armed == 5 || armed == -1)  // 100 ms in 20 ms units; -1 if this test was that slow
      << "armed again by the first command: " << armed;
  ASSERT_TRUE(arm->deactivate());
  EXPECT_EQ(servo(1)["bus_watchdog"], 0);
}

TEST_F(ArmOverPty, ReadsAreStampedOnTheLoopsClock) {
  start();
  ASSERT_TRUE(arm->configure()) << arm->why();
  const hal::MonotonicClock mono;
  const std::int64_t before = mono.now_ns();
  ASSERT_EQ(arm->read(state), hal::IoStatus::kOk);
  EXPECT_GE(state.stamp_ns, before) << "no clock given: CLOCK_MONOTONIC";
  EXPECT_LE(state.stamp_ns, mono.now_ns());
  hal::SteppedClock loop_clock;  // the hil loop's virtual time
  ASSERT_EQ(loop_clock.sleep_until(123'000'000), hal::WaitResult::kOnTime);
  arm->set_clock(&loop_clock);
  ASSERT_EQ(arm->read(state), hal::IoStatus::kOk);
  EXPECT_EQ(state.stamp_ns, 123'000'000);
}

TEST_F(ArmOverPty, ActivatesWithoutMovingFollowsTargetsAndTorquesOff) {
  start();
  ASSERT_TRUE(arm->configure()) << arm->why();
  EXPECT_EQ(arm->state(), hal::ArmState::kInactive);
  EXPECT_FALSE(servo(2)["torque"].get<bool>());
  ASSERT_TRUE(arm->activate()) << arm->why();
  EXPECT_TRUE(servo(2)["torque"].get<bool>());
  EXPECT_TRUE(servo(3)["torque"].get<bool>()) << "the shadow follows its master's torque";
  ASSERT_EQ(arm->read(state), hal::IoStatus::kOk);
  ASSERT_EQ(state.count, 7);
  for (int j = 0; j < 6; ++j)
    EXPECT_NEAR(state.position[j], 0.0, 2 * kTick) << j;  // firmware-sim servos start centred
  const double g0 = state.position[6];
  std::array<double, 7> target = {0.2, -0.3, 0.4, 0.1, -0.2, 0.5, 0.5};
  for (int k = 0; k < 60; ++k) {
    ASSERT_EQ(arm->write(target), hal::IoStatus::kOk);
    std::this_thread::sleep_for(20ms);
    ASSERT_NE(arm->read(state), hal::IoStatus::kFault);
  }
  for (int j = 0; j < 7; ++j)
    EXPECT_NEAR(state.position[j], target[j], j == 6 ? 0.01 : 3 * kTick) << j;
  EXPECT_NE(g0, state.position[6]);
  // The shadow went with its master (mirrored shaft, same reported position).
  EXPECT_NEAR(servo(3)["position"].get<int>(), servo(2)["position"].get<int>(), 3);
  ASSERT_TRUE(arm->deactivate()) << arm->why();
  for (int id : {1, 2, 3, 4, 5, 6, 7, 8, 9})
    EXPECT_FALSE(servo(id)["torque"].get<bool>()) << id;
  EXPECT_EQ(arm->write(target), hal::IoStatus::kNotReady);
}

TEST_F(ArmOverPty, ALargeLegalOffsetNeitherMovesTheArmAtActivationNorWhenItHolds) {
  start();
  // Replace the calibration: every joint's zero far from the servo's centre.
  hal::DxlArmConfig c;
  c.name = "left";
  c.bus.path = sim->pty("arm");
  c.bus.timing.margin = 50ms;
  c.calibration = puppet_left();
  const char* joints[] = {"waist",        "shoulder",    "elbow",
                          "forearm_roll", "wrist_angle", "wrist_rotate"};
  for (int k = 0; k < 6; ++k)
    c.calibration.joints.push_back({joints[k], {k % 2 ? -3.1 : 3.1, k % 3 ? 1 : -1, {}, {}}});
  c.bus_watchdog_ms = 0;
  arm = std::make_unique<hal::DxlArm>(c);
  std::array<int, 10> before{};
  for (int id = 1; id <= 9; ++id)
    before[static_cast<std::size_t>(id)] = servo(id)["position"].get<int>();
  ASSERT_TRUE(arm->configure()) << arm->why();
  ASSERT_TRUE(arm->activate()) << arm->why();
  for (int k = 0; k < 30; ++k) {
    ASSERT_EQ(arm->read(state), hal::IoStatus::kOk);
    // What a holding controller sends: where the arm is.
    ASSERT_EQ(arm->write(std::span<const double>(state.position.data(), 7)), hal::IoStatus::kOk);
  }
  for (int id = 1; id <= 9; ++id) {
    EXPECT_EQ(servo(id)["goal"].get<int>(), before[static_cast<std::size_t>(id)]) << "ID " << id;
    EXPECT_NEAR(servo(id)["position"].get<int>(), before[static_cast<std::size_t>(id)], 1)
        << "ID " << id;
  }
}

TEST_F(ArmOverPty, TheServosOwnLimitRegistersNarrowTheJointsRange) {
  start();
  {
    // Someone narrowed the waist in the servo itself (its EEPROM), and ruined the shoulder's.
    auto bus = open_bus(sim->pty("arm"));
    ASSERT_TRUE(bus);
    ASSERT_TRUE(bus->write_value(1, protocol::reg::kMaxPositionLimit, 4, 3000).ok());
    ASSERT_TRUE(bus->write_value(1, protocol::reg::kMinPositionLimit, 4, 1000).ok());
  }
  ASSERT_TRUE(arm->configure()) << arm->why();
  double lo = 0, hi = 0;
  arm->limits(0, lo, hi);
  EXPECT_NEAR(lo, (1000 - 2048) * kTick, 1e-12);
  EXPECT_NEAR(hi, (3000 - 2048) * kTick, 1e-12);
  arm->limits(1, lo, hi);  // the shoulder keeps the layout's 841..2867
  EXPECT_NEAR(lo, (841 - 2048) * kTick, 1e-12);
  ASSERT_TRUE(arm->deactivate());
  arm.reset();
  {
    auto bus = open_bus(sim->pty("arm"));
    ASSERT_TRUE(bus);
    ASSERT_TRUE(bus->write_value(2, protocol::reg::kMinPositionLimit, 4, 3000).ok());
    ASSERT_TRUE(bus->write_value(2, protocol::reg::kMaxPositionLimit, 4, 3100).ok());
  }
  hal::DxlArmConfig c;
  c.name = "left";
  c.bus.path = sim->pty("arm");
  c.bus.timing.margin = 50ms;
  c.calibration = puppet_left();
  hal::DxlArm again(c);
  EXPECT_FALSE(again.configure());
  EXPECT_NE(
      std::string(again.why()).find("ID 2 (shoulder)'s position limit registers (3000..3100)"),
      std::string::npos)
      << again.why();
}

// A loaded machine loses a reply now and then (3 of 8 starts with --wire-timing): one lost at
// any exchange of configure, activate or deactivate is asked again, not an aborted start.
TEST_F(ArmOverPty, OneReplyLostAtAnyExchangeOfASetUpIsAskedAgain) {
  start();
  const auto dropped = [&] {
    return nlohmann::json::parse(sim->command("status"))["status"][0]["dropped"].get<int>();
  };
  hal::DxlArmConfig c;
  c.name = "left";
  c.bus.path = sim->pty("arm");
  c.bus.timing.margin = 50ms;
  c.calibration = puppet_left();
  int k = 0;
  for (;; ++k) {
    ASSERT_LT(k, 1000) << "the set-up never ran out of replies";
    const int before = dropped();
    ASSERT_EQ(sim->command("drop arm 1 after=" + std::to_string(k)).rfind("ok", 0), 0u);
    hal::DxlArm fresh(c);
    ASSERT_TRUE(fresh.configure()) << "reply " << k << " lost: " << fresh.why();
    ASSERT_TRUE(fresh.activate()) << "reply " << k << " lost: " << fresh.why();
    ASSERT_TRUE(fresh.deactivate()) << "reply " << k << " lost: " << fresh.why();
    const bool fired = dropped() == before + 1;
    ASSERT_EQ(sim->command("clear arm"), "ok clear arm");
    if (!fired) break;  // past the last reply of the sequence
  }
  EXPECT_GT(k, 60) << "every exchange of a nine-servo set-up was tried";
  // Three in a row at one exchange is a broken link, named as one.
  ASSERT_EQ(sim->command("drop arm 3 after=12").rfind("ok", 0), 0u);
  hal::DxlArm broken(c);
  EXPECT_FALSE(broken.configure());
  EXPECT_NE(std::string(broken.why()).find("timeout"), std::string::npos) << broken.why();
}

// A reply later than the loop's margin (a busy host, a slow adapter) is not a lost one at set-up:
// each try waits ten times longer (2, 20, 200 ms), and the loop gets its own margin back.
TEST_F(ArmOverPty, ASlowReplyAtSetUpIsWaitedForLongerOnEachTryAndTheLoopKeepsItsMargin) {
  start();
  hal::DxlArmConfig c;
  c.name = "left";
  c.bus.path = sim->pty("arm");
  c.bus.timing.margin = 2ms;  // the dxl backend's
  c.calibration = puppet_left();
  ASSERT_EQ(sim->command("delay arm 60 2").rfind("ok", 0), 0u);
  hal::DxlArm slow(c);
  ASSERT_TRUE(slow.configure()) << "two replies 60 ms late: " << slow.why();
  ASSERT_TRUE(slow.activate()) << slow.why();
  ASSERT_EQ(sim->command("clear arm"), "ok clear arm");
  ASSERT_EQ(sim->command("delay arm 60 1").rfind("ok", 0), 0u);
  hal::JointState s;
  EXPECT_EQ(slow.read(s), hal::IoStatus::kStale)
      << "a tick's read waits its 2 ms margin, not the set-up's longer one";
  ASSERT_EQ(sim->command("clear arm"), "ok clear arm");
  slow.deactivate();
}

TEST_F(ArmOverPty, AMissingServoIsNamedAtConfigure) {
  start({"--fault", "silence arm 4", "--fault", "silence arm 5"});
  EXPECT_FALSE(arm->configure());
  const std::string why(arm->why());
  EXPECT_NE(why.find("ID 4 (elbow), ID 5 (elbow_shadow)"), std::string::npos) << why;
  EXPECT_NE(why.find("check its power"), std::string::npos) << why;
  EXPECT_EQ(arm->state(), hal::ArmState::kUnconfigured);
  EXPECT_EQ(arm->read(state), hal::IoStatus::kNotReady);
}

TEST_F(ArmOverPty, TheWrongArmOnTheBusIsRefused) {
  start({}, "wx250s");  // a leader arm where the follower should be
  EXPECT_FALSE(arm->configure());
  const std::string why(arm->why());
  EXPECT_NE(why.find("ID 1 (waist) is model 1020 (XM430-W350), the vx300s layout expects 1120"),
            std::string::npos)
      << why;
}

TEST_F(ArmOverPty, AnAlertIsAFaultACorruptReplyIsStaleAndRecovers) {
  start();
  ASSERT_TRUE(arm->configure() && arm->activate()) << arm->why();
  ASSERT_EQ(arm->read(state), hal::IoStatus::kOk);
  const auto before = state.position;
  ASSERT_EQ(sim->command("corrupt arm 1").rfind("ok", 0), 0u);
  EXPECT_EQ(arm->read(state), hal::IoStatus::kStale);
  EXPECT_EQ(state.position, before) << "a missed reply keeps the last good values";
  EXPECT_EQ(arm->read(state), hal::IoStatus::kOk) << "the next tick retries";
  ASSERT_EQ(sim->command("hwerror arm 4 overload").rfind("ok", 0), 0u);
  EXPECT_EQ(arm->read(state), hal::IoStatus::kFault);
  const std::string why(arm->why());
  EXPECT_NE(why.find("servo ID 4 (elbow) raised its alert"), std::string::npos) << why;
}

TEST_F(ArmOverPty, AVanishedPortIsStaleUntilItComesBack) {
  start({"--link-dir", ::testing::TempDir() + "/avaloha_arm_links_" + std::to_string(getpid())});
  ASSERT_TRUE(arm->configure() && arm->activate()) << arm->why();
  ASSERT_EQ(sim->command("unplug arm 400").rfind("ok", 0), 0u);
  EXPECT_EQ(arm->read(state), hal::IoStatus::kStale);
  std::array<double, 7> hold{};
  std::copy_n(state.position.begin(), 7, hold.begin());
  EXPECT_EQ(arm->write(hold), hal::IoStatus::kStale);
  hal::IoStatus s = hal::IoStatus::kStale;
  for (int k = 0; k < 200 && s != hal::IoStatus::kOk; ++k) {
    std::this_thread::sleep_for(20ms);
    s = arm->read(state);
  }
  EXPECT_EQ(s, hal::IoStatus::kOk) << "the bus reconnects to the replugged adapter";
  EXPECT_GE(arm->bus()->bus_counters().reconnects, 1u);
}

TEST_F(ArmOverPty, ReadAndWriteAllocateNothingOver1000Ticks) {
  start();
  ASSERT_TRUE(arm->configure() && arm->activate()) << arm->why();
  std::array<double, 7> target{};
  ASSERT_EQ(arm->read(state), hal::IoStatus::kOk);
  std::copy_n(state.position.begin(), 7, target.begin());
  std::size_t allocations = 0;
  int ok = 0;
  {
    CountAllocations count;
    for (int k = 0; k < 1000; ++k) {
      target[0] = 0.3 * std::sin(k * 0.01);
      ok += arm->read(state) == hal::IoStatus::kOk;
      arm->write(target);
    }
    allocations = count.allocations();
  }
  EXPECT_EQ(allocations, 0u);
  EXPECT_EQ(ok, 1000);
}

}  // namespace
}  // namespace avaloha::testing
