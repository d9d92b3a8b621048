// The loop's bus stage over arms on ports of their own (one worker thread per bus) and its latch:
// reads that overlap, arms that share a port taking turns, a slow bus that costs only its own
// arm, and a teleop message that arrives during the bus read taken by that same tick. Each test
// synchronises on events it controls (a rendezvous inside read(), a gate the controller opens),
// never on sleeps.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "host/teleop.hpp"
#include "support/fake_arm.hpp"

namespace avaloha::testing {
namespace {

using namespace std::chrono_literals;

// Arms that meet inside read(): each read waits until `expected` reads are in at once, up to a
// bound. Only arms read at the same time can all meet.
struct Rendezvous {
  std::mutex m;
  std::condition_variable cv;
  int inside = 0, generation = 0, expected = 0;
  std::chrono::milliseconds bound{10'000};
  bool meet() {
    std::unique_lock lock(m);
    const int gen = generation;
    if (++inside == expected) {
      inside = 0;
      ++generation;
      cv.notify_all();
      return true;
    }
    if (cv.wait_for(lock, bound, [&] { return generation != gen; })) return true;
    --inside;  // gave up: the next round starts afresh
    return false;
  }
};

class BusArm final : public FakeArm {
 public:
  explicit BusArm(std::string port) : FakeArm(port), port_(std::move(port)) {}
  std::string_view io_channel() const noexcept override { return port_; }
  hal::IoStatus read(hal::JointState& out) noexcept override {
    out.count = 1;
    out.position[0] = 0.0;
    if (++calls == 1) return hal::IoStatus::kOk;  // the loop's start read, before any worker
    if (on_loop_thread.load() && std::this_thread::get_id() != loop_thread) on_loop_thread = false;
    bool ok = true;
    if (rendezvous) ok = rendezvous->meet();
    if (gate) {
      std::unique_lock lock(gate->m);
      gate->cv.wait(lock, [&] { return gate->open; });
    }
    return ok ? hal::IoStatus::kOk : hal::IoStatus::kStale;
  }
  hal::IoStatus write(std::span<const double>) noexcept override {
    ++writes;
    return hal::IoStatus::kOk;
  }

  struct Gate {
    std::mutex m;
    std::condition_variable cv;
    bool open = false;
    void release() {
      {
        std::lock_guard lock(m);
        open = true;
      }
      cv.notify_all();
    }
  };
  Rendezvous* rendezvous = nullptr;
  Gate* gate = nullptr;
  std::thread::id loop_thread = std::this_thread::get_id();
  std::atomic<bool> on_loop_thread{true};
  std::atomic<int> calls{0}, writes{0};

 private:
  std::string port_;
};

class Ticks final : public hal::Clock {
 public:
  std::int64_t now_ns() const noexcept override { return now; }
  hal::WaitResult sleep_until(std::int64_t d) noexcept override {
    now = std::max(now, d);
    return hal::WaitResult::kOnTime;
  }
  bool simulated() const noexcept override { return true; }
  std::int64_t now = 0;
};

TEST(ParallelBuses, ArmsOnPortsOfTheirOwnAreReadAtTheSameTime) {
  Rendezvous meet;
  meet.expected = 5;
  std::vector<std::unique_ptr<BusArm>> owned;
  std::vector<hal::Arm*> arms;
  for (int i = 0; i < 5; ++i) {
    owned.push_back(std::make_unique<BusArm>("/dev/ttyDXL_" + std::to_string(i)));
    owned.back()->rendezvous = &meet;
    arms.push_back(owned.back().get());
  }
  Ticks clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.period_ns = 5'000'000;
  lc.max_ticks = 20;
  host::Loop loop(lc, arms, {}, clock, hold);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  EXPECT_EQ(loop.bus_workers(), 5);
  // Every tick all five reads met inside read(): none was stale, so they overlapped.
  EXPECT_EQ(loop.safety().stale_reads, 0);
  EXPECT_EQ(loop.safety().late_exchanges, 0);
  for (const auto& a : owned) {
    EXPECT_EQ(a->writes.load(), 20);
    EXPECT_FALSE(a->on_loop_thread.load());
  }
}

TEST(ParallelBuses, OneAfterAnotherTheSameArmsCannotMeetSoTheSwitchIsReal) {
  Rendezvous meet;
  meet.expected = 2;
  meet.bound = 20ms;  // each read gives up: nobody else can be inside it
  BusArm a("/dev/ttyDXL_a"), b("/dev/ttyDXL_b");
  a.rendezvous = b.rendezvous = &meet;
  hal::Arm* arms[] = {&a, &b};
  Ticks clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.period_ns = 5'000'000;
  lc.max_ticks = 3;
  lc.parallel_buses = false;
  host::Loop loop(lc, arms, {}, clock, hold);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  EXPECT_EQ(loop.bus_workers(), 0);
  EXPECT_EQ(loop.safety().stale_reads, 6);
  EXPECT_TRUE(a.on_loop_thread.load());
}

TEST(ParallelBuses, ArmsThatShareAPortTakeTurnsOnTheLoopThread) {
  BusArm a("/dev/ttyUSB0"), b("/dev/ttyUSB0"), c("/dev/ttyUSB1");
  hal::Arm* arms[] = {&a, &b, &c};
  Ticks clock;
  host::HoldController hold;
  host::LoopConfig lc;
  lc.period_ns = 5'000'000;
  lc.max_ticks = 50;
  host::Loop loop(lc, arms, {}, clock, hold);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  EXPECT_EQ(loop.bus_workers(), 1);  // only the arm alone on its port
  EXPECT_TRUE(a.on_loop_thread.load());
  EXPECT_TRUE(b.on_loop_thread.load());
  EXPECT_FALSE(c.on_loop_thread.load());
  EXPECT_EQ(a.writes.load(), 50);
  EXPECT_EQ(c.writes.load(), 50);
}

// Opens the slow arm's gate at one tick: the test's own event, not a sleep.
class OpensAt final : public host::Controller {
 public:
  OpensAt(BusArm::Gate& gate, std::int64_t tick) : gate_(gate), tick_(tick) {}
  const char* name() const noexcept override { return "opens"; }
  bool decide(const host::TickInput& in, host::Command&) noexcept override {
    if (in.tick == tick_) gate_.release();
    return true;
  }

 private:
  BusArm::Gate& gate_;
  std::int64_t tick_;
};

TEST(ParallelBuses, ASlowBusIsItsOwnArmsStaleReadAndTheOtherArmsAreWrittenEveryTick) {
  BusArm::Gate gate;
  BusArm slow("/dev/ttyDXL_slow"), fast1("/dev/ttyDXL_1"), fast2("/dev/ttyDXL_2");
  slow.gate = &gate;  // its first tick's read hangs until the controller opens it
  hal::Arm* arms[] = {&fast1, &slow, &fast2};
  hal::MonotonicClock clock;  // real deadlines: the budget is what lets the tick go on
  OpensAt ctl(gate, 3);
  host::LoopConfig lc;
  lc.period_ns = 400'000'000;
  lc.read_budget_ns = 200'000'000;
  lc.max_ticks = 6;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  EXPECT_EQ(fast1.writes.load(), 6);
  EXPECT_EQ(fast2.writes.load(), 6);
  // Ticks 0-3 found the slow bus busy (a stale read each, no write for 0-2); tick 3's write goes
  // out if the read ended once the gate opened, else tick 4's; 4 and 5 are whole exchanges.
  EXPECT_EQ(loop.safety().stale_reads, 4);
  EXPECT_GE(slow.writes.load(), 2);
  EXPECT_LE(slow.writes.load(), 3);
  EXPECT_GE(loop.safety().late_exchanges, 7);
}

// The clock moves only inside one bus read, tick 2's, by 1 ms (the start read is call 1).
class ReadMovesTime final : public FakeArm {
 public:
  explicit ReadMovesTime(Ticks& clock) : FakeArm("middle"), clock_(clock) {}
  hal::IoStatus read(hal::JointState& out) noexcept override {
    out.count = 1;
    if (++calls_ == 4) clock_.now += 1'000'000;
    return hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double>) noexcept override { return hal::IoStatus::kOk; }

 private:
  Ticks& clock_;
  int calls_ = 0;
};

TEST(LoopLatch, AMessageThatArrivesDuringTheBusReadIsTakenByThatTick) {
  Ticks clock;
  ReadMovesTime arm(clock);
  hal::Arm* arms[] = {&arm};
  // Ticks start at 0, 10, 20 ... ms; tick 2's read lasts from 20 to 21 ms. A message at 20.5 ms
  // arrives during it: a latch after the read takes it at tick 2, one before it at tick 3.
  host::teleop::Message m;
  m.tracked = host::teleop::kHeadTracked;
  std::vector<host::teleop::TimedMessage> trace;
  m.seq = 1;
  m.stamp_ms = 1;
  trace.push_back({20'500'000, m});
  m.seq = 2;
  m.stamp_ms = 2;
  trace.push_back({1'000'000'000, m});  // after the run: the trace has not ended
  host::teleop::TraceSource source(std::move(trace));
  host::teleop::TeleopArms roles;  // no arm driven: only when it takes its messages matters
  host::teleop::TeleopParams params;
  params.head = false;
  host::teleop::TeleopController ctl(roles, params, source);
  host::LoopConfig lc;
  lc.period_ns = 10'000'000;
  lc.max_ticks = 5;
  host::Loop loop(lc, arms, {}, clock, ctl);
  ASSERT_EQ(loop.run(), host::StopReason::kTicksDone) << loop.why();
  ASSERT_EQ(ctl.log().size(), 1u);
  EXPECT_EQ(ctl.log()[0].tick, 2);
  EXPECT_EQ(host::stage_name(host::Stage::kLatchToWrite), "latch_to_write");
  EXPECT_EQ(loop.timing()[host::Stage::kLatchToWrite].count(), 5);
}

}  // namespace
}  // namespace avaloha::testing
