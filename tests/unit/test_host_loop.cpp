// The host loop over test arms and clocks, without MuJoCo (so it runs under the sanitizers too):
// the safety guard, faults, stop requests and deadlines.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <thread>
#include <vector>

#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "support/fake_arm.hpp"

namespace avaloha::testing {
namespace {

// A test arm: counts lifecycle calls, can fault, and holds what it was told.
class TestArm final : public hal::Arm {
 public:
  std::string_view name() const noexcept override { return "test"; }
  int joint_count() const noexcept override { return 2; }
  std::string_view joint_name(int j) const noexcept override { return j ? "b" : "a"; }
  void limits(int, double& lo, double& hi) const noexcept override {
    lo = -1;
    hi = 1;
  }
  bool configure() override { return true; }
  bool activate() override {
    active = true;
    return true;
  }
  bool deactivate() override {
    active = false;
    ++deactivations;
    return true;
  }
  hal::ArmState state() const noexcept override {
    return active ? hal::ArmState::kActive : hal::ArmState::kInactive;
  }
  std::string_view why() const noexcept override { return ""; }
  hal::IoStatus read(hal::JointState& out) noexcept override {
    out.count = 2;
    out.position = {last[0], last[1]};
    ++reads;
    if (reads == fault_at) return hal::IoStatus::kFault;
    return reads >= stale_from && reads < stale_until ? hal::IoStatus::kStale : hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double> t) noexcept override {
    last = {t[0], t[1]};
    written.push_back(last);
    return hal::IoStatus::kOk;
  }
  bool active = false;
  int deactivations = 0, reads = 0, fault_at = -1, stale_from = 1 << 30, stale_until = 1 << 30;
  std::array<double, 2> last{0, 0};
  std::vector<std::array<double, 2>> written;
};

// Steps a counter instead of time: deterministic deadlines for the guard tests.
class CountingClock final : public hal::Clock {
 public:
  std::int64_t now_ns() const noexcept override { return now; }
  hal::WaitResult sleep_until(std::int64_t d) noexcept override {
    if (now >= d) return hal::WaitResult::kLate;
    now = d;
    return hal::WaitResult::kOnTime;
  }
  bool simulated() const noexcept override { return true; }
  std::int64_t now = 0;
};

// These tests run at a 1 us period to check the guard's other rules; the safety envelope's
// speeds (pi rad/s) would hold every target near where it started, so they lift it.
void lift_envelope(host::LoopConfig& lc) {
  for (auto& arm : lc.envelope)
    for (auto& j : arm) {
      j.max_velocity = 1e18;
      j.max_acceleration = 1e30;
    }
}

class Scripted final : public host::Controller {
 public:
  explicit Scripted(std::vector<std::array<double, 2>> q) : q_(std::move(q)) {}
  const char* name() const noexcept override { return "scripted"; }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    if (in.tick >= static_cast<std::int64_t>(q_.size())) return false;  // goes quiet
    out.q[0][0] = q_[in.tick][0];
    out.q[0][1] = q_[in.tick][1];
    out.valid[0] = true;
    return true;
  }

 private:
  std::vector<std::array<double, 2>> q_;
};

TEST(HostLoopGuard, NanIsHeldLimitsAndStepsAreClippedSilenceIsWatched) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  const double nan = std::nan("");
  Scripted ctl({{0.1, 0.1}, {nan, 0.2}, {5.0, -0.2}, {0.5, -0.2}, {0.5, -0.2}});
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 12;
  lc.max_step = 0.25;
  lc.watchdog_ticks = 3;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  ASSERT_EQ(arm.written.size(), 12u);
  EXPECT_DOUBLE_EQ(arm.written[0][0], 0.1);
  EXPECT_DOUBLE_EQ(arm.written[1][0], 0.1);  // the NaN command held the last target
  EXPECT_DOUBLE_EQ(arm.written[1][1], 0.1);
  EXPECT_DOUBLE_EQ(arm.written[2][0], 0.35);  // 5.0: clipped to 1.0, then to one step of 0.25
  EXPECT_DOUBLE_EQ(arm.written[3][0], 0.5);
  EXPECT_DOUBLE_EQ(arm.written[11][0], 0.5);  // quiet controller: holds
  EXPECT_EQ(loop.safety().non_finite_commands, 1);
  EXPECT_GE(loop.safety().limit_clips, 1);
  EXPECT_GE(loop.safety().step_clips, 1);
  EXPECT_EQ(loop.safety().watchdog_holds, 12 - 5 - 3);
  EXPECT_EQ(arm.deactivations, 1);
  EXPECT_EQ(clock.now, 12 * 1000);
}

TEST(HostLoopEnvelope, AJumpAtStartIsRampedFromTheMeasuredPositionWithinSpeedAndAcceleration) {
  TestArm arm;
  arm.last = {0.5, -0.5};  // where the arm is when the loop starts
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  // From the first tick on the controller wants the other end of the range at once.
  Scripted ctl(std::vector<std::array<double, 2>>(100, {-0.9, 0.9}));
  host::LoopConfig lc;
  lc.period_ns = 20'000'000;  // 50 Hz
  lc.max_ticks = 100;
  lc.max_step = 10;  // the per-tick clip alone would let it jump
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  const double dt = 0.02, v = lc.envelope[0][0].max_velocity,
               a = lc.envelope[0][0].max_acceleration;
  std::array<double, 2> prev = {0.5, -0.5}, prev_v = {0, 0};
  double fastest = 0;
  for (const auto& w : arm.written) {
    for (int j = 0; j < 2; ++j) {
      const double vel = (w[j] - prev[j]) / dt;
      EXPECT_LE(std::abs(vel), v + 1e-9);
      EXPECT_LE(std::abs(vel - prev_v[j]), a * dt + 1e-9);
      EXPECT_GE(w[j], -1.0);
      EXPECT_LE(w[j], 1.0);
      fastest = std::max(fastest, std::abs(vel));
      prev_v[j] = vel;
      prev[j] = w[j];
    }
  }
  // It started where the arm was (the first step is one tick's acceleration) and got there.
  EXPECT_NEAR(arm.written[0][0], 0.5, a * dt * dt + 1e-12);
  EXPECT_DOUBLE_EQ(arm.written.back()[0], -0.9);
  EXPECT_DOUBLE_EQ(arm.written.back()[1], 0.9);
  EXPECT_GT(fastest, 1.0);  // it did move at speed on the way, not at a crawl
  EXPECT_GT(loop.safety().envelope_clips, 0);
}

TEST(HostLoopEnvelope, ACommandWithinTheEnvelopeIsFollowedExactly) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  // From rest, 0.3 rad either way at 0.5 Hz: at most 0.94 rad/s and 3 rad/s^2, inside pi rad/s
  // and 8 rad/s^2.
  std::vector<std::array<double, 2>> q;
  for (int k = 0; k < 150; ++k) {
    const double t = (k + 1) * 0.02, x = 0.3 * (1 - std::cos(3.14159265358979 * t));
    q.push_back({x, -x});
  }
  Scripted ctl(q);
  host::LoopConfig lc;
  lc.period_ns = 20'000'000;
  lc.max_ticks = 150;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  ASSERT_EQ(arm.written.size(), q.size());
  for (std::size_t k = 0; k < q.size(); ++k) {
    EXPECT_EQ(arm.written[k][0], q[k][0]) << k;  // bit for bit: replays stay replays
    EXPECT_EQ(arm.written[k][1], q[k][1]) << k;
  }
  EXPECT_EQ(loop.safety().envelope_clips, 0);
}

// A goal that jumps (a takeover, a hand-back, a leader brought in line) is a place to stop at:
// the target gets there as fast as the envelope allows and does not ring past it, even when it
// jumps again while the target is on its way (it went 50 % past before: 0.07 rad on 0.15).
// Braking a tick at a time leaves at most one tick's acceleration step, a dt^2, of overshoot.
TEST(HostLoopEnvelope, AGoalThatJumpsIsReachedWithoutRingingPastIt) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  std::vector<std::array<double, 2>> q;
  for (int k = 0; k < 120; ++k) {
    const double x = k < 10 ? 0.0 : k < 13 ? 0.077 : k < 60 ? 0.153 : -0.4;
    q.push_back({x, -x});
  }
  Scripted ctl(q);
  host::LoopConfig lc;
  lc.period_ns = 20'000'000;
  lc.max_ticks = 120;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  ASSERT_EQ(arm.written.size(), q.size());
  const double slack = lc.envelope[0][0].max_acceleration * 0.02 * 0.02;
  for (std::size_t k = 0; k < q.size(); ++k) {
    EXPECT_LE(arm.written[k][0], 0.153 + slack) << k;
    EXPECT_GE(arm.written[k][1], -0.153 - slack) << k;
    if (k >= 60) {
      EXPECT_GE(arm.written[k][0], -0.4 - slack) << k;
    }
  }
  EXPECT_DOUBLE_EQ(arm.written[59][0], 0.153) << "there before the next jump";
  EXPECT_DOUBLE_EQ(arm.written.back()[0], -0.4);
  EXPECT_DOUBLE_EQ(arm.written.back()[1], 0.4);
}

TEST(HostLoopEnvelope, AnEnvelopeWithNoRoomRefusesToStart) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.envelope[0][1].lower = 2.0;  // above the arm's own upper limit of 1
  host::Loop loop(lc, arms, {}, clock, hold);
  EXPECT_EQ(loop.run(), host::StopReason::kStartFailed);
  EXPECT_NE(loop.why().find("joint b"), std::string::npos) << loop.why();
  EXPECT_TRUE(arm.written.empty());
}

// Answers an input that arrived 300 ns before every other tick (and one from the future, which
// is no latency to count).
class AnsweringInput final : public host::Controller {
 public:
  const char* name() const noexcept override { return "answering"; }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    if (in.tick % 2 == 0) out.input_ns = in.now_ns - 300;
    if (in.tick == 5) out.input_ns = in.now_ns + 1000;
    return true;
  }
};

TEST(HostLoopTiming, ACommandThatAnswersAnInputIsTimedFromItsArrivalToTheWrite) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  clock.now = 1'000'000;  // inputs before it are at a time >= 0
  AnsweringInput ctl;
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 10;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  const auto& wait = loop.timing()[host::Stage::kInputWait];
  const auto& total = loop.timing()[host::Stage::kInputToWrite];
  EXPECT_EQ(wait.count(), 5);  // ticks 0, 2, 4, 6, 8; not the input from the future
  EXPECT_EQ(wait.max(), 300);
  EXPECT_EQ(total.count(), 5);
  EXPECT_GE(total.min(), 300);  // the wait plus the tick's decide, IK, guard and write
  EXPECT_EQ(host::stage_name(host::Stage::kInputToWrite), "input_to_write");
}

TEST(HostLoopGuard, AnArmFaultStopsTheLoopAndDeactivatesEveryArm) {
  TestArm a, b;
  b.fault_at = 6;  // the start read is 1
  hal::Arm* arms[] = {&a, &b};
  CountingClock clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 100;
  host::Loop loop(lc, arms, {}, clock, hold);
  EXPECT_EQ(loop.run(), host::StopReason::kArmFault);
  EXPECT_NE(loop.why().find("tick 4"), std::string::npos) << loop.why();
  EXPECT_EQ(loop.ticks(), 4);
  EXPECT_EQ(a.deactivations, 1);
  EXPECT_EQ(b.deactivations, 1);
}

TEST(HostLoopGuard, AStaleArmHoldsThenStopsWithTheBlackBoxOfItsLastTicks) {
  TestArm arm;
  arm.stale_from = 4;   // tick 2 onwards (read 1 is the start read)
  arm.stale_until = 7;  // three stale ticks: held, then it recovers
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  Scripted ctl({{0.1, 0}, {0.2, 0}, {0.3, 0}, {0.4, 0}, {0.5, 0}, {0.6, 0}, {0.7, 0}, {0.8, 0}});
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 8;
  lc.max_stale_ticks = 3;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  ASSERT_EQ(arm.written.size(), 8u);
  EXPECT_DOUBLE_EQ(arm.written[1][0], 0.2);
  for (int t = 2; t <= 4; ++t)
    EXPECT_DOUBLE_EQ(arm.written[t][0], 0.2) << "stale tick " << t << " holds";
  EXPECT_DOUBLE_EQ(arm.written[5][0], 0.45) << "then it moves on, one max step at a time";
  EXPECT_EQ(loop.safety().stale_reads, 3);

  // Stale for longer than allowed: a safe stop, and the black box has the ticks up to it.
  TestArm gone;
  gone.stale_from = 6;  // tick 4 onwards
  hal::Arm* arms2[] = {&gone};
  CountingClock clock2;
  host::HoldController hold;
  lc.max_ticks = 100;
  lc.black_box_ticks = 5;
  host::Loop loop2(lc, arms2, {}, clock2, hold);
  EXPECT_EQ(loop2.run(), host::StopReason::kArmFault);
  EXPECT_NE(loop2.why().find("arm test: no fresh joint state for 4 ticks"), std::string::npos)
      << loop2.why();
  EXPECT_EQ(gone.deactivations, 1);
  const auto box = loop2.black_box();
  ASSERT_EQ(box.size(), 5u);
  EXPECT_EQ(box.back().tick, 7);
  EXPECT_EQ(box.front().tick, 3);
  EXPECT_EQ(box.front().read_status[0], hal::IoStatus::kOk);
  EXPECT_EQ(box.back().read_status[0], hal::IoStatus::kStale);
  EXPECT_EQ(box.back().joints, 2);
}

// A camera that delivers a few frames and then nothing.
class StallingCamera final : public hal::Camera {
 public:
  std::string_view name() const noexcept override { return "cam"; }
  int width() const noexcept override { return 2; }
  int height() const noexcept override { return 1; }
  hal::IoStatus latest(hal::FrameView& out) noexcept override {
    out = {rgb_.data(), 2, 1, 0, seq_};
    if (++calls_ > 3) return hal::IoStatus::kStale;
    ++seq_;
    return hal::IoStatus::kOk;
  }

 private:
  std::array<std::uint8_t, 6> rgb_{};
  std::uint64_t seq_ = 0;
  int calls_ = 0;
};

TEST(HostLoopGuard, ACameraThatStopsDeliveringIsCountedAndTheArmsGoOn) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  StallingCamera cam;
  hal::Camera* cams[] = {&cam};
  CountingClock clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 10;
  host::Loop loop(lc, arms, cams, clock, hold);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  EXPECT_EQ(loop.safety().stale_frames, 7);
  EXPECT_EQ(arm.written.size(), 10u);
}

// Gives a Cartesian target every tick; the test solver answers on even ticks only.
class Reaching final : public host::Controller {
 public:
  const char* name() const noexcept override { return "reaching"; }
  bool decide(const host::TickInput&, host::Command& out) noexcept override {
    out.cartesian[0].kind = host::CartesianTarget::Kind::kPose;
    out.cartesian[0].position = {0.5, 0, 0};
    return true;
  }
};
class EvenSolver final : public host::CartesianSolver {
 public:
  bool solve(int, const hal::JointState&, std::span<const double>, const host::CartesianTarget& t,
             std::span<double> q) noexcept override {
    if (calls++ % 2) return false;
    q[0] = t.position[0];
    q[1] = std::nan("");  // the guard still checks what the IK gives
    return true;
  }
  int calls = 0;
};

TEST(HostLoopGuard, CartesianTargetsGoThroughTheIkStageAndItsFailuresHold) {
  TestArm arm;
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  Reaching reach;
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 4;
  {
    host::Loop loop(lc, arms, {}, clock, reach);  // no solver: every Cartesian target holds
    ASSERT_EQ(loop.run(), host::StopReason::kTicksDone);
    EXPECT_EQ(loop.safety().ik_failures, 4);
    EXPECT_DOUBLE_EQ(arm.written.back()[0], 0.0);
  }
  arm.written.clear();
  EvenSolver solver;
  host::Loop loop(lc, arms, {}, clock, reach);
  loop.set_cartesian_solver(&solver);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone);
  EXPECT_EQ(loop.safety().ik_solves, 2);
  EXPECT_EQ(loop.safety().ik_failures, 2);
  EXPECT_EQ(loop.safety().non_finite_commands, 2) << "a NaN from the IK is held by the guard";
  EXPECT_EQ(loop.timing()[host::Stage::kIk].count(), 4);
  for (const auto& w : arm.written)
    EXPECT_DOUBLE_EQ(w[0], 0.0);
}

TEST(HostLoopGuard, AStopRequestFinishesTheTickAndDeactivates) {
  TestArm a;
  hal::Arm* arms[] = {&a};
  CountingClock clock;
  host::HoldController hold;
  std::atomic<bool> stop{true};
  host::Loop loop(host::LoopConfig{}, arms, {}, clock, hold);
  EXPECT_EQ(loop.run(&stop), host::StopReason::kStopRequested);
  EXPECT_EQ(a.deactivations, 1);
}

// A tick that overruns by three periods is counted once, the missed periods are dropped, and the
// loop does not burst to catch up.
class SlowOnce final : public host::Controller {
 public:
  const char* name() const noexcept override { return "slow once"; }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    if (in.tick == 3) std::this_thread::sleep_for(std::chrono::milliseconds(17));
    out.valid[0] = false;
    return true;
  }
};

// One joint with a hard stop at `stop` below it: past it the joint stays and the effort rises
// with how far the goal presses into the stop (a servo's current against a bracket).
class StopArm final : public FakeArm {
 public:
  explicit StopArm(double stop) : FakeArm("stop", 1, -2, 2, "wrist"), stop_(stop) {}
  hal::IoStatus read(hal::JointState& out) noexcept override {
    out.count = 1;
    out.position[0] = std::max(goal, stop_);
    out.effort[0] = 1000.0 * std::max(0.0, stop_ - goal);
    lowest = std::min(lowest, goal);
    return hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double> t) noexcept override {
    goal = t[0];
    return hal::IoStatus::kOk;
  }
  double goal = 0.1, lowest = 0.1;

 private:
  double stop_;
};

TEST(SweepController, FindsAHardStopBacksOffSweepsTheOtherWayAndReturnsToItsStart) {
  StopArm arm(-0.5);
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  host::SweepParams p;
  p.lower = -1.5;
  p.upper = 0.8;
  p.step = 0.01;
  p.spike = 50;  // 0.05 rad into the stop
  p.back_off = 0.1;
  p.settle_ticks = 5;
  host::SweepController sweep(p);
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 2000;
  host::Loop loop(lc, arms, {}, clock, sweep);
  EXPECT_EQ(loop.run(), host::StopReason::kControllerFinished) << loop.why();
  ASSERT_TRUE(sweep.low_stop().has_value());
  EXPECT_NEAR(*sweep.low_stop(), -0.5, 1e-9);   // measured where the joint stayed
  EXPECT_GT(arm.lowest, -0.5 - 0.08);           // it pressed two ticks past the threshold, no more
  EXPECT_FALSE(sweep.high_stop().has_value());  // the way up was free
  EXPECT_NEAR(arm.goal, 0.1, 1e-9);             // back where it started
  EXPECT_LT(loop.ticks(), 1000);
}

TEST(SweepController, AJointThatStallsWithoutCurrentCountsAsStoppedThere) {
  StopArm arm(-0.3);
  hal::Arm* arms[] = {&arm};
  CountingClock clock;
  host::SweepParams p;
  p.lower = -1.0;
  p.upper = 0.5;
  p.step = 0.05;
  p.spike = 1e9;  // never: only the stall can tell
  p.stall_ticks = 20;
  p.settle_ticks = 2;
  host::SweepController sweep(p);
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lift_envelope(lc);
  lc.max_ticks = 2000;
  lc.max_step = 1.0;
  host::Loop loop(lc, arms, {}, clock, sweep);
  EXPECT_EQ(loop.run(), host::StopReason::kControllerFinished) << loop.why();
  ASSERT_TRUE(sweep.low_stop().has_value());
  EXPECT_NEAR(*sweep.low_stop(), -0.3, 1e-9);
}

TEST(HostLoopDeadlines, AnOverrunIsCountedAndSkippedNotBurst) {
  TestArm a;
  hal::Arm* arms[] = {&a};
  hal::MonotonicClock clock;
  SlowOnce slow;
  host::LoopConfig lc;
  lc.period_ns = 5'000'000;
  lc.max_ticks = 8;
  host::Loop loop(lc, arms, {}, clock, slow);
  const auto t0 = clock.now_ns();
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone);
  const auto elapsed = clock.now_ns() - t0;
  EXPECT_GE(loop.timing().overruns, 1);
  EXPECT_GE(loop.timing().skipped_ticks, 2);
  // 8 ticks + 3 dropped periods: never less than that on the grid (a burst would finish sooner).
  EXPECT_GE(elapsed, (8 + 2) * lc.period_ns);
  EXPECT_GT(loop.timing()[host::Stage::kJitter].count(), 0);
}

}  // namespace
}  // namespace avaloha::testing
