// LCM telemetry over memq:// (never the machine's network): every tick arrives on its three
// channels with the loop's values, the event log holds the same events, another thread's message
// goes beside them, and bad URLs say so.
#include <gtest/gtest.h>

#include <avaloha_lcm/joint_command_t.hpp>
#include <avaloha_lcm/joint_state_t.hpp>
#include <avaloha_lcm/tick_timing_t.hpp>
#include <filesystem>
#include <lcm/lcm-cpp.hpp>
#include <thread>
#include <type_traits>

#include "host/lcm_telemetry.hpp"

namespace avaloha::testing {
namespace {

host::TickRecord record(std::int64_t tick) {
  host::TickRecord r;
  r.tick = tick;
  r.now_ns = tick * 40'000'000;
  r.joints = 21;
  r.arms = 3;
  for (int k = 0; k < 21; ++k) {
    r.position[k] = 0.01 * k + tick;
    r.velocity[k] = -0.5 * k;
    r.command[k] = 0.02 * k - tick;
  }
  r.read_status[1] = hal::IoStatus::kStale;
  r.operated[1] = tick % 2 ? 1 : 0;  // the right arm an operator's on odd ticks
  r.stage_ns = {1000 + tick, 2, 3, 4, 5, 6};
  r.stale_reads = tick / 2;
  return r;
}

// Subscribes through LCM's C API: the C++ wrapper's typed callbacks of Debian's 1.3.1 header
// receive a wrong user pointer under AddressSanitizer (the C path gets it right).
struct Received {
  std::vector<avaloha_lcm::joint_state_t> states;
  std::vector<avaloha_lcm::joint_command_t> commands;
  std::vector<avaloha_lcm::tick_timing_t> timings;
  template <class T>
  static void on(const lcm_recv_buf_t* rbuf, const char*, void* user) {
    T msg;
    if (msg.decode(rbuf->data, 0, static_cast<int>(rbuf->data_size)) < 0) return;
    auto* self = static_cast<Received*>(user);
    if constexpr (std::is_same_v<T, avaloha_lcm::joint_state_t>) self->states.push_back(msg);
    if constexpr (std::is_same_v<T, avaloha_lcm::joint_command_t>) self->commands.push_back(msg);
    if constexpr (std::is_same_v<T, avaloha_lcm::tick_timing_t>) self->timings.push_back(msg);
  }
};

TEST(Telemetry, EveryTickArrivesOnItsChannelsAndInTheLog) {
  const auto log = std::filesystem::path(::testing::TempDir()) /
                   ("avaloha_telemetry_" + std::to_string(getpid()) + ".lcmlog");
  host::TelemetryConfig c;
  c.url = "memq://";
  c.prefix = "TEST_";
  c.log_path = log.string();
  host::LcmTelemetry tel(c);
  Received got;
  lcm_t* c_lcm = tel.lcm().getUnderlyingLCM();
  lcm_subscribe(c_lcm, "TEST_JOINT_STATE", &Received::on<avaloha_lcm::joint_state_t>, &got);
  lcm_subscribe(c_lcm, "TEST_JOINT_COMMAND", &Received::on<avaloha_lcm::joint_command_t>, &got);
  lcm_subscribe(c_lcm, "TEST_TICK_TIMING", &Received::on<avaloha_lcm::tick_timing_t>, &got);
  for (int t = 0; t < 50; ++t)
    tel.on_tick(record(t));
  tel.finish();
  while (tel.lcm().handleTimeout(0) > 0) {
  }
  EXPECT_EQ(tel.published(), 50);
  EXPECT_EQ(tel.dropped(), 0);
  ASSERT_EQ(got.states.size(), 50u);
  ASSERT_EQ(got.commands.size(), 50u);
  ASSERT_EQ(got.timings.size(), 50u);
  for (int t = 0; t < 50; ++t) {
    const auto& s = got.states[t];
    EXPECT_EQ(s.tick, t);
    EXPECT_EQ(s.utime, t * 40'000);
    EXPECT_EQ(s.num_joints, 21);
    EXPECT_DOUBLE_EQ(s.position[20], 0.2 + t);
    EXPECT_DOUBLE_EQ(s.velocity[3], -1.5);
    EXPECT_EQ(s.position[21], 0.0);  // unused entries are zero
    EXPECT_EQ(s.read_status[1], 1);  // stale
    EXPECT_DOUBLE_EQ(got.commands[t].target[1], 0.02 - t);
    EXPECT_EQ(got.commands[t].num_arms, 3);
    EXPECT_EQ(got.commands[t].operated[1], t % 2) << "who commanded the right arm";
    EXPECT_EQ(got.commands[t].operated[0], 0);
    EXPECT_EQ(got.timings[t].read_ns, 1000 + t);
    EXPECT_EQ(got.timings[t].ik_ns, 4);
    EXPECT_EQ(got.timings[t].write_ns, 6);
    EXPECT_EQ(got.timings[t].stale_reads, t / 2);
  }
  // The event log: lcm-logplayer's format, the same 150 events in order.
  lcm::LogFile in(log.string(), "r");
  ASSERT_TRUE(in.good());
  int events = 0;
  std::int64_t last_tick = -1;
  while (const lcm::LogEvent* e = in.readNextEvent()) {
    ++events;
    if (e->channel != "TEST_JOINT_STATE") continue;
    avaloha_lcm::joint_state_t s;
    ASSERT_EQ(s.decode(e->data, 0, e->datalen), e->datalen);
    EXPECT_EQ(s.tick, last_tick + 1);
    EXPECT_EQ(e->timestamp, s.utime);
    last_tick = s.tick;
  }
  EXPECT_EQ(events, 150);
  EXPECT_EQ(last_tick, 49);
}

TEST(Telemetry, AMessageFromAnotherThreadGoesBesideTheTicksStampedWithTheLastTick) {
  const auto log = std::filesystem::path(::testing::TempDir()) /
                   ("avaloha_telemetry_beside_" + std::to_string(getpid()) + ".lcmlog");
  host::TelemetryConfig c;
  c.url = "memq://";
  c.prefix = "TEST_";
  c.log_path = log.string();
  host::LcmTelemetry tel(c);
  struct Got {
    std::vector<std::uint8_t> bytes;
    static void on(const lcm_recv_buf_t* rbuf, const char*, void* user) {
      const auto* d = static_cast<const std::uint8_t*>(rbuf->data);
      static_cast<Got*>(user)->bytes.assign(d, d + rbuf->data_size);
    }
  } got;
  lcm_subscribe(tel.lcm().getUnderlyingLCM(), "TEST_SIDE", &Got::on, &got);
  for (int t = 0; t < 10; ++t)
    tel.on_tick(record(t));
  // The event: the publisher thread has sent all ten (a bounded wait on its counter).
  for (int spins = 0; tel.published() < 10 && spins < 20'000'000; ++spins)
    std::this_thread::yield();
  ASSERT_EQ(tel.published(), 10);
  const std::vector<std::uint8_t> side = {1, 2, 3, 250};
  std::thread other([&] { EXPECT_TRUE(tel.publish_beside("SIDE", side.data(), 4)); });
  other.join();
  // Drained, the thread is gone but the log is open: a last word lands after every tick.
  for (int t = 10; t < 20; ++t)
    tel.on_tick(record(t));
  tel.drain();
  EXPECT_EQ(tel.published(), 20);
  EXPECT_TRUE(tel.publish_beside("SIDE", side.data(), 4));
  tel.finish();
  EXPECT_FALSE(tel.publish_beside("SIDE", side.data(), 4)) << "accepted after finish";
  while (tel.lcm().handleTimeout(0) > 0) {
  }
  EXPECT_EQ(got.bytes, side);
  lcm::LogFile in(log.string(), "r");
  ASSERT_TRUE(in.good());
  int events = 0;
  std::int64_t last_number = -1;
  std::vector<std::pair<int, std::int64_t>> sides;  // (position in the log, stamp)
  while (const lcm::LogEvent* e = in.readNextEvent()) {
    ++events;
    EXPECT_EQ(e->eventnum, last_number + 1) << "one numbering for both threads";
    last_number = e->eventnum;
    if (e->channel != "TEST_SIDE") continue;
    sides.emplace_back(events, e->timestamp);
    const auto* d = static_cast<const std::uint8_t*>(e->data);
    EXPECT_EQ(std::vector<std::uint8_t>(d, d + e->datalen), side);
  }
  EXPECT_EQ(events, 62);
  ASSERT_EQ(sides.size(), 2u);
  // Each stamped with the last tick before it (the loop's time, not the wall clock).
  EXPECT_EQ(sides[0], std::make_pair(31, std::int64_t{9 * 40'000}));
  EXPECT_EQ(sides[1], std::make_pair(62, std::int64_t{19 * 40'000}));
}

TEST(Telemetry, AFullQueueDropsInsteadOfWaiting) {
  host::TelemetryConfig c;
  c.url = "memq://";
  c.queue_ticks = 4;
  host::LcmTelemetry tel(c);
  for (int t = 0; t < 5000; ++t)
    tel.on_tick(record(t));
  tel.finish();
  EXPECT_EQ(tel.published() + tel.dropped(), 5000);
  tel.on_tick(record(1));  // after finish: counted, never blocks
  EXPECT_EQ(tel.published() + tel.dropped(), 5001);
}

TEST(Telemetry, ABadUrlOrLogPathSaysWhich) {
  host::TelemetryConfig c;
  c.url = "bogus://nowhere";
  try {
    host::LcmTelemetry tel(c);
    ADD_FAILURE() << "accepted a bogus URL";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("bogus://nowhere"), std::string::npos) << e.what();
  }
  c.url = "memq://";
  c.log_path = "/nonexistent/dir/x.lcmlog";
  EXPECT_THROW(host::LcmTelemetry tel(c), std::runtime_error);
}

}  // namespace
}  // namespace avaloha::testing
