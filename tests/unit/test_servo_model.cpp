// firmware-sim's servo model and chain, driven in-process with real packets.
#include <gtest/gtest.h>

#include <array>
#include <vector>

#include "fwsim/chain.hpp"
#include "protocol/control_table.hpp"
#include "protocol/packet.hpp"
#include "protocol/parser.hpp"

namespace avaloha::fwsim {
namespace {

namespace p = avaloha::protocol;
using Bytes = std::vector<std::uint8_t>;
constexpr std::uint32_t k1M = 1000000;

class ChainTest : public ::testing::Test {
 protected:
  Chain chain{*p::find_layout("vx300s"), {}, 7};

  // Sends an encoded instruction; returns the status packets the chain answers with.
  std::vector<Bytes> send(const p::Encoded& e, std::uint32_t baud = k1M) {
    p::PacketParser in(p::PacketParser::Mode::kInstruction);
    std::span<const std::uint8_t> s(buf.data(), e.size);
    EXPECT_EQ(in.next(s), p::ParseEvent::kPacket);
    std::vector<Reply> replies;
    chain.handle(in.packet(), baud, replies);
    std::vector<Bytes> out;
    for (auto& r : replies)
      out.push_back(r.bytes);
    last_delays.clear();
    for (auto& r : replies)
      last_delays.push_back(r.delay_us);
    return out;
  }
  // The error byte and data of a single status.
  std::pair<std::uint8_t, Bytes> status_of(const Bytes& b) {
    p::PacketParser st;
    std::span<const std::uint8_t> s(b);
    EXPECT_EQ(st.next(s), p::ParseEvent::kPacket);
    return {st.packet().error(), Bytes(st.packet().data().begin(), st.packet().data().end())};
  }
  std::uint8_t write(std::uint8_t id, std::uint16_t addr, std::uint32_t value, std::uint8_t size) {
    std::uint8_t d[4];
    p::put_le(std::span(d, size), value);
    const auto r = send(p::encode_write(buf, id, addr, std::span<const std::uint8_t>(d, size)));
    return r.empty() ? 0xFF : status_of(r[0]).first;
  }
  std::int32_t read(std::uint8_t id, std::uint16_t addr, std::uint8_t size) {
    const auto r = send(p::encode_read(buf, id, addr, size));
    EXPECT_EQ(r.size(), 1u);
    return p::get_le_signed(status_of(r.at(0)).second);
  }

  std::array<std::uint8_t, p::kMaxPacketSize> buf{};
  std::vector<std::uint32_t> last_delays;
};

TEST_F(ChainTest, PingReportsModels) {
  const auto r = send(p::encode_ping(buf, 1));
  ASSERT_EQ(r.size(), 1u);
  const auto [error, data] = status_of(r[0]);
  EXPECT_EQ(error, 0);
  ASSERT_EQ(data.size(), 3u);
  EXPECT_EQ(p::get_le(std::span<const std::uint8_t>(data).first(2)), 1120u);
  const auto all = send(p::encode_ping(buf, p::kBroadcastId));
  EXPECT_EQ(all.size(), 9u);
}

TEST_F(ChainTest, EepromWriteRefusedWhileTorqueOn) {
  EXPECT_EQ(write(1, p::reg::kReturnDelayTime, 10, 1), 0);
  EXPECT_EQ(write(1, p::reg::kTorqueEnable, 1, 1), 0);
  EXPECT_EQ(write(1, p::reg::kReturnDelayTime, 20, 1),
            static_cast<std::uint8_t>(p::StatusError::kAccessError));
  EXPECT_EQ(read(1, p::reg::kReturnDelayTime, 1), 10);
}

TEST_F(ChainTest, OutOfRangeAndLimitErrors) {
  EXPECT_EQ(write(1, p::reg::kOperatingMode, 2, 1),
            static_cast<std::uint8_t>(p::StatusError::kDataRangeError));
  // The shoulder's limits are 841..2867: a goal outside is a limit error.
  EXPECT_EQ(write(2, p::reg::kGoalPosition, 3000, 4),
            static_cast<std::uint8_t>(p::StatusError::kDataLimitError));
  EXPECT_EQ(write(2, p::reg::kGoalPosition, 2000, 4), 0);
  EXPECT_EQ(write(1, p::reg::kPresentPosition, 5, 4),
            static_cast<std::uint8_t>(p::StatusError::kAccessError));
  EXPECT_EQ(write(1, p::reg::kGoalPosition, 5, 2),
            static_cast<std::uint8_t>(p::StatusError::kDataLengthError));
  EXPECT_EQ(write(1, 14, 1, 1), static_cast<std::uint8_t>(p::StatusError::kAccessError));
}

TEST_F(ChainTest, ReadOutsideTableIsAccessError) {
  const auto r = send(p::encode_read(buf, 1, 700, 4));
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(status_of(r[0]).first, static_cast<std::uint8_t>(p::StatusError::kAccessError));
}

TEST_F(ChainTest, ShadowFollowsThroughSecondaryIdSilently) {
  // ID 3 is the shoulder shadow with Secondary ID 2.
  EXPECT_EQ(write(2, p::reg::kTorqueEnable, 1, 1), 0);
  EXPECT_EQ(read(3, p::reg::kTorqueEnable, 1), 1);
  const std::uint8_t ids[] = {2};
  std::uint8_t d[4];
  p::put_le(d, 2500);
  EXPECT_TRUE(send(p::encode_sync_write(buf, p::reg::kGoalPosition, 4, ids, d)).empty());
  chain.advance(2.0);
  EXPECT_NEAR(read(2, p::reg::kPresentPosition, 4), 2500, 2);
  EXPECT_NEAR(read(3, p::reg::kPresentPosition, 4), 2500, 2);
  // Reverse (master) and forward (shadow) report the same value from mirrored shafts.
  EXPECT_EQ(chain.find(2)->physical_position() + chain.find(3)->physical_position(), 4096);
  // Through the Secondary ID only RAM is writable, and nothing answers.
  write(2, p::reg::kTorqueEnable, 0, 1);
  chain.find(2)->write(p::reg::kId, Bytes{50}, false);  // frees ID 2 so only the shadow hears it
  std::uint8_t rdt = 7;
  EXPECT_TRUE(send(p::encode_write(buf, 2, p::reg::kReturnDelayTime, std::span(&rdt, 1))).empty());
  EXPECT_EQ(read(3, p::reg::kReturnDelayTime, 1), 0);
  std::uint8_t led = 1;
  EXPECT_TRUE(send(p::encode_write(buf, 2, p::reg::kLed, std::span(&led, 1))).empty());
  EXPECT_EQ(read(3, p::reg::kLed, 1), 1);
}

TEST_F(ChainTest, ReverseModeMirrorsPositions) {
  // Shoulder (2) is reversed: a goal above centre moves the shaft below it.
  write(2, p::reg::kTorqueEnable, 1, 1);
  write(2, p::reg::kGoalPosition, 2548, 4);
  chain.advance(2.0);
  EXPECT_NEAR(chain.find(2)->physical_position(), 2048 - 500, 2);
  EXPECT_NEAR(read(2, p::reg::kPresentPosition, 4), 2548, 2);
}

TEST_F(ChainTest, MotionFollowsTheProfile) {
  write(1, p::reg::kTorqueEnable, 1, 1);
  write(1, p::reg::kProfileVelocity, 50, 4);  // 50 * 0.229 rpm = 781 pulses/s
  write(1, p::reg::kGoalPosition, 3048, 4);
  chain.advance(0.5);
  const auto mid = read(1, p::reg::kPresentPosition, 4);
  EXPECT_GT(mid, 2048 + 250);
  EXPECT_LT(mid, 2048 + 450);  // velocity-limited, not a jump
  EXPECT_EQ(read(1, p::reg::kMoving, 1), 1);
  chain.advance(2.0);
  EXPECT_NEAR(read(1, p::reg::kPresentPosition, 4), 3048, 1);
  EXPECT_EQ(read(1, p::reg::kMoving, 1), 0);
}

TEST_F(ChainTest, CurrentRisesUnderLoadAndOverloadShutsDown) {
  write(9, p::reg::kTorqueEnable, 1, 1);
  chain.advance(0.1);
  const auto idle = std::abs(read(9, p::reg::kPresentCurrent, 2));
  chain.find(9)->set_external_load({800, 0, 4095});
  chain.advance(0.1);
  const auto loaded = std::abs(read(9, p::reg::kPresentCurrent, 2));
  EXPECT_GT(loaded, idle + 500);
  chain.find(9)->set_external_load({5000, 0, 4095});  // pinned at the current limit
  chain.advance(1.5);
  EXPECT_EQ(read(9, p::reg::kHardwareErrorStatus, 1), p::hw_error::kOverload);
  EXPECT_EQ(read(9, p::reg::kTorqueEnable, 1), 0);
  const auto r = send(p::encode_ping(buf, 9));
  EXPECT_TRUE(status_of(r[0]).first & p::kAlertBit);
  EXPECT_EQ(write(9, p::reg::kTorqueEnable, 1, 1) & 0x7F,
            static_cast<std::uint8_t>(p::StatusError::kResultFail));
  send(p::encode_reboot(buf, 9));
  chain.advance(avaloha::fwsim::Servo::kBootSeconds + 0.01);
  EXPECT_EQ(read(9, p::reg::kHardwareErrorStatus, 1), 0);
}

// Fidelity found by driving firmware-sim with ROBOTIS's own SDK (issue 18 item 12): each of
// these hides a class of bring-up mistake when the simulator is kinder than the servo.
TEST_F(ChainTest, ARebootedServoAnswersItsRebootThenIsDeafWhileItBoots) {
  ASSERT_EQ(send(p::encode_reboot(buf, 4)).size(), 1u) << "the reply comes before the boot";
  EXPECT_TRUE(send(p::encode_ping(buf, 4)).empty()) << "a real servo is unreachable now";
  EXPECT_EQ(write(4, p::reg::kLed, 1, 1), 0xFF) << "nor does it execute";
  chain.advance(avaloha::fwsim::Servo::kBootSeconds - 0.05);
  EXPECT_TRUE(send(p::encode_ping(buf, 4)).empty());
  chain.advance(0.06);
  EXPECT_EQ(send(p::encode_ping(buf, 4)).size(), 1u) << "booted";
  EXPECT_EQ(send(p::encode_ping(buf, 5)).size(), 1u) << "the others never stopped answering";
}

TEST_F(ChainTest, AHomingOffsetOutsideItsWindowIsIgnoredInPositionMode) {
  const auto present = [&] { return read(1, p::reg::kPresentPosition, 4); };
  chain.advance(0.01);
  const auto at = present();
  ASSERT_EQ(read(1, p::reg::kOperatingMode, 1), 3) << "position mode";
  ASSERT_EQ(write(1, p::reg::kHomingOffset, 1024, 4), 0);
  chain.advance(0.01);
  EXPECT_EQ(present(), at + 1024) << "within -1024..1024: honoured";
  ASSERT_EQ(write(1, p::reg::kHomingOffset, 2000, 4), 0);
  chain.advance(0.01);
  EXPECT_EQ(present(), at) << "outside: stored but ignored (e-manual, Homing Offset)";
  EXPECT_EQ(read(1, p::reg::kHomingOffset, 4), 2000);
  ASSERT_EQ(write(1, p::reg::kOperatingMode, 4, 1), 0);  // extended position: the whole range
  chain.advance(0.01);
  EXPECT_EQ(present(), at + 2000);
}

TEST_F(ChainTest, TwoServosGivenOneIdBothExecuteAndTheirRepliesCollide) {
  ASSERT_EQ(write(2, p::reg::kId, 1, 1), 0);  // a bare ID write onto a taken ID
  const auto r = send(p::encode_ping(buf, 1));
  ASSERT_EQ(r.size(), 1u) << "one stream of bytes on the wire";
  p::PacketParser st;
  std::span<const std::uint8_t> s(r[0]);
  p::ParseEvent ev = p::ParseEvent::kNone;
  bool whole = false;
  while ((ev = st.next(s)) != p::ParseEvent::kNone)
    whole = whole || ev == p::ParseEvent::kPacket;
  EXPECT_FALSE(whole) << "no valid status packet comes out of a collision";
  EXPECT_EQ(chain.stats().collisions, 1u);
  // Both executed the write (a real pair does): both LEDs on.
  std::uint8_t d = 1;
  send(p::encode_write(buf, 1, p::reg::kLed, std::span<const std::uint8_t>(&d, 1)));
  int lit = 0;
  for (const auto& sv : chain.servos())
    lit += sv.id() == 1 && sv.register_value(p::reg::kLed) == 1;
  EXPECT_EQ(lit, 2);
}

TEST_F(ChainTest, RegWriteAndAction) {
  std::uint8_t d[4];
  p::put_le(d, 123);
  send(p::encode_reg_write(buf, 1, p::reg::kProfileVelocity, d));
  EXPECT_EQ(read(1, p::reg::kRegisteredInstruction, 1), 1);
  EXPECT_EQ(read(1, p::reg::kProfileVelocity, 4), 0);
  send(p::encode_action(buf, p::kBroadcastId));
  EXPECT_EQ(read(1, p::reg::kProfileVelocity, 4), 123);
  EXPECT_EQ(read(1, p::reg::kRegisteredInstruction, 1), 0);
}

TEST_F(ChainTest, FactoryResetAndBaud) {
  EXPECT_EQ(read(4, p::reg::kBaudRate, 1), 3);
  send(p::encode_factory_reset(buf, 4, p::ResetOption::kAllButId));
  // Now at 57600 and RDT 250: silent at 1 Mbps, present at 57600.
  EXPECT_TRUE(send(p::encode_ping(buf, 4)).empty());
  const auto r = send(p::encode_ping(buf, 4), 57600);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(last_delays[0], 500u);
}

TEST_F(ChainTest, SyncReadAnswersInOrderWithReturnDelay) {
  write(1, p::reg::kReturnDelayTime, 50, 1);
  const std::uint8_t ids[] = {1, 2, 9};
  const auto r = send(p::encode_sync_read(buf, p::reg::kPresentPosition, 4, ids));
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(last_delays[0], 100u);
  EXPECT_EQ(last_delays[1], 0u);
  chain.faults().silent.insert(2);
  const auto r2 = send(p::encode_sync_read(buf, p::reg::kPresentPosition, 4, ids));
  EXPECT_EQ(r2.size(), 2u);
  // Fast sync read: one packet, truncated where the silent servo would be.
  const auto f = send(p::encode_fast_sync_read(buf, p::reg::kPresentPosition, 4, ids));
  ASSERT_EQ(f.size(), 1u);
  EXPECT_EQ(f[0].size(), 8u + 8u);
}

TEST_F(ChainTest, StatusReturnLevelZeroAnswersOnlyPing) {
  write(1, p::reg::kStatusReturnLevel, 0, 1);
  std::uint8_t led = 1;
  EXPECT_TRUE(send(p::encode_write(buf, 1, p::reg::kLed, std::span(&led, 1))).empty());
  EXPECT_TRUE(send(p::encode_read(buf, 1, p::reg::kLed, 1)).empty());
  EXPECT_EQ(send(p::encode_ping(buf, 1)).size(), 1u);
}

// The e-manual: a goal's range is set by its limit register, and a servo answers Data Limit
// Error (0x06) past it, also past the table's widest range (ROBOTIS's SDK users check 0x06).
TEST_F(ChainTest, AGoalPastItsLimitRegisterIsADataLimitErrorAsOnAServo) {
  const auto limit_error = static_cast<std::uint8_t>(p::StatusError::kDataLimitError);
  EXPECT_EQ(write(1, p::reg::kGoalPwm, 886, 2), limit_error);  // past PWM Limit 885
  EXPECT_EQ(write(1, p::reg::kGoalPwm, -886, 2), limit_error);
  EXPECT_EQ(write(1, 36, 500, 2), 0);  // PWM Limit lowered (EEPROM, torque off)
  EXPECT_EQ(write(1, p::reg::kGoalPwm, 501, 2), limit_error);
  EXPECT_EQ(write(1, p::reg::kGoalPwm, 500, 2), 0);
  EXPECT_EQ(write(1, p::reg::kVelocityLimit, 100, 4), 0);
  EXPECT_EQ(write(1, p::reg::kGoalVelocity, 101, 4), limit_error);
  EXPECT_EQ(write(1, p::reg::kGoalVelocity, 2000, 4), limit_error);
  EXPECT_EQ(write(1, p::reg::kGoalVelocity, -100, 4), 0);
  EXPECT_EQ(write(1, p::reg::kCurrentLimit, 300, 2), 0);
  EXPECT_EQ(write(1, p::reg::kGoalCurrent, 301, 2), limit_error);
  EXPECT_EQ(write(1, p::reg::kGoalCurrent, 300, 2), 0);
}

TEST_F(ChainTest, BusWatchdogStopsAndLocksGoals) {
  write(1, p::reg::kTorqueEnable, 1, 1);
  write(1, p::reg::kBusWatchdog, 5, 1);  // 100 ms
  write(1, p::reg::kGoalPosition, 3000, 4);
  chain.advance(0.2);
  EXPECT_EQ(read(1, p::reg::kBusWatchdog, 1), -1);
  EXPECT_EQ(write(1, p::reg::kGoalPosition, 2048, 4),
            static_cast<std::uint8_t>(p::StatusError::kDataRangeError));
  write(1, p::reg::kBusWatchdog, 0, 1);
  EXPECT_EQ(write(1, p::reg::kGoalPosition, 2048, 4), 0);
}

TEST_F(ChainTest, FaultsAlterReplies) {
  chain.faults().corrupt.remaining = 1;
  auto r = send(p::encode_ping(buf, 1));
  p::PacketParser st;
  std::span<const std::uint8_t> s(r[0]);
  EXPECT_EQ(st.next(s), p::ParseEvent::kBadCrc);
  chain.faults().drop.remaining = 1;
  EXPECT_TRUE(send(p::encode_ping(buf, 1)).empty());
  EXPECT_EQ(send(p::encode_ping(buf, 1)).size(), 1u);  // once only
  EXPECT_EQ(chain.stats().dropped, 1u);
  EXPECT_EQ(chain.stats().corrupted, 1u);
}

TEST(Layouts, FactoryIdMustExist) {
  LayoutOptions o;
  o.factory_ids = {42};
  EXPECT_THROW(Chain(*p::find_layout("vx300s"), o, 1), std::invalid_argument);
}

}  // namespace
}  // namespace avaloha::fwsim
