// The host loop over test arms and clocks, without MuJoCo (so it runs under the sanitizers too):
// the safety guard, faults, stop requests and deadlines.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <thread>
#include <vector>

#include "host/controllers.hpp"
#include "host/loop.hpp"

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
    return ++reads == fault_at ? hal::IoStatus::kFault : hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double> t) noexcept override {
    last = {t[0], t[1]};
    written.push_back(last);
    return hal::IoStatus::kOk;
  }
  bool active = false;
  int deactivations = 0, reads = 0, fault_at = -1;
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

TEST(HostLoopGuard, AnArmFaultStopsTheLoopAndDeactivatesEveryArm) {
  TestArm a, b;
  b.fault_at = 6;  // the start read is 1
  hal::Arm* arms[] = {&a, &b};
  CountingClock clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.period_ns = 1000;
  lc.max_ticks = 100;
  host::Loop loop(lc, arms, {}, clock, hold);
  EXPECT_EQ(loop.run(), host::StopReason::kArmFault);
  EXPECT_NE(loop.why().find("tick 4"), std::string::npos) << loop.why();
  EXPECT_EQ(loop.ticks(), 4);
  EXPECT_EQ(a.deactivations, 1);
  EXPECT_EQ(b.deactivations, 1);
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
