// The servo-maintenance library (hal/servo_maintenance.hpp) against firmware-sim's servos on a
// pty: strict values, checked writes, ID moves that cannot leave two servos on one ID, a
// replacement moved into its place, reboot-and-wait; every refusal a typed error.
#include "hal/servo_maintenance.hpp"

#include <gtest/gtest.h>

#include "support/fwsim_fixture.hpp"

namespace avaloha::testing {
namespace {

namespace t = hal::maintenance;
using Kind = t::MaintenanceError::Kind;
namespace p = protocol;

const p::RegisterInfo& reg(const char* name) {
  const auto ref = p::find_register(*p::find_model(1020), name);  // XM430-W350
  EXPECT_TRUE(ref.has_value()) << name;
  return *ref->info;
}

TEST(DxlTool, RawValuesMustBeWholeNumbersAndNothingElse) {
  const auto& goal = reg("goal_position");
  EXPECT_EQ(t::parse_value(goal, "2048", false).value(), 2048);
  EXPECT_EQ(t::parse_value(goal, "0x800", false).value(), 2048);
  EXPECT_EQ(t::parse_value(goal, "-5", false).value(), -5);
  EXPECT_EQ(t::parse_value(goal, "010", false).value(), 10);  // decimal, not octal
  for (const char* bad : {"1e3", "1.9", "2048abc", "", " 12", "0x", "99999999999999999999"}) {
    const auto r = t::parse_value(goal, bad, false);
    ASSERT_FALSE(r) << bad;
    EXPECT_EQ(r.error().kind, Kind::kBadValue);
    EXPECT_TRUE(r.error().bad_input());
    EXPECT_NE(r.error().message.find("goal_position"), std::string::npos) << r.error().message;
  }
}

TEST(DxlTool, SiValuesAreFiniteNumbersInTheRegistersUnit) {
  const auto& goal = reg("goal_position");
  EXPECT_EQ(t::parse_value(goal, "0.5", true).value(), 2374);  // 0.5 rad from the centre
  EXPECT_EQ(t::parse_value(goal, "0", true).value(), 2048);
  for (const char* bad : {"nan", "inf", "0.5rad", "1e300"})
    EXPECT_FALSE(t::parse_value(goal, bad, true)) << bad;
  const auto unitless = t::parse_value(reg("operating_mode"), "3", true);
  ASSERT_FALSE(unitless);
  EXPECT_NE(unitless.error().message.find("no SI unit"), std::string::npos);
}

class DxlToolBus : public ::testing::Test {
 protected:
  void SetUp() override {
    sim = start_fwsim({"--bus", "arm=vx300s"});
    ASSERT_TRUE(sim);
    bus = open_bus(sim->pty("arm"));
    ASSERT_TRUE(bus);
  }
  std::unique_ptr<app::FirmwareSimProcess> sim;
  std::optional<hal::DxlBus> bus;
};

TEST_F(DxlToolBus, AnIdWriteIsRefusedAndSetIdRefusesATakenId) {
  auto model = t::probe_model(*bus, 9);
  ASSERT_TRUE(model) << model.error().message;
  const auto bare = t::write_register(*bus, **model, 9, "id", 8);
  ASSERT_FALSE(bare);
  EXPECT_EQ(bare.error().kind, Kind::kCheckedMove) << bare.error().message;
  EXPECT_EQ(bare.error().subject, "id");
  EXPECT_EQ(bare.error().value, 8);
  const auto taken = t::set_id(*bus, 9, 8);
  ASSERT_FALSE(taken);
  EXPECT_EQ(taken.error().kind, Kind::kIdTaken);
  EXPECT_FALSE(taken.error().bad_input());
  EXPECT_NE(taken.error().message.find("already taken"), std::string::npos);
  // Both still answer where they were: nothing was written.
  EXPECT_EQ(bus->ping(9).link, hal::LinkStatus::kOk);
  EXPECT_EQ(bus->ping(8).link, hal::LinkStatus::kOk);
  const auto moved = t::set_id(*bus, 9, 12);
  ASSERT_TRUE(moved) << moved.error().message;
  EXPECT_EQ(moved->old, 9);
  EXPECT_EQ(bus->ping(12).link, hal::LinkStatus::kOk);
}

TEST_F(DxlToolBus, EverySpellingAndAddressOfTheIdAndBaudIsRefusedAndNothingIsWritten) {
  auto model = t::probe_model(*bus, 1);
  ASSERT_TRUE(model) << model.error().message;
  // The ID: names in every form, its address in decimal and hex.
  for (const char* name : {"id", "ID", "Id", " id", "7", "0x07", "0X7"}) {
    const auto r = t::write_register(*bus, **model, 1, name, 8);
    if (std::string_view(name) == " id") {
      // Not a register name at all: refused as unknown, still nothing written.
      ASSERT_FALSE(r) << name;
      continue;
    }
    ASSERT_FALSE(r) << name;
    EXPECT_EQ(r.error().kind, Kind::kCheckedMove) << name << ": " << r.error().message;
    EXPECT_EQ(r.error().subject, "id") << name;
  }
  for (const char* name :
       {"baud_rate", "Baud_Rate", "baud-rate", "Baud Rate", "BAUD_RATE", "8", "0x08"}) {
    const auto r = t::write_register(*bus, **model, 9, name, 1);
    ASSERT_FALSE(r) << name;
    EXPECT_EQ(r.error().kind, Kind::kCheckedMove) << name << ": " << r.error().message;
    EXPECT_EQ(r.error().subject, "baud_rate") << name;
  }
  // Nothing moved: servo 1 still answers alone at 1, servo 9 at 1 Mbps (register 8 still 3).
  EXPECT_EQ(bus->ping(1).link, hal::LinkStatus::kOk);
  EXPECT_EQ(bus->ping(8).link, hal::LinkStatus::kOk);
  const std::string names[] = {"id", "baud_rate"};
  const auto back = t::read_registers(*bus, **model, 9, names);
  ASSERT_TRUE(back) << back.error().message;
  EXPECT_EQ(back->at(0).raw, 9);
  EXPECT_EQ(back->at(1).raw, 3);
}

TEST_F(DxlToolBus, SafetyRegistersNeedTheOverrideWhateverTheirSpelling) {
  auto model = t::probe_model(*bus, 1);
  ASSERT_TRUE(model);
  for (const char* name : {"operating_mode", "Operating Mode", "11", "drive-mode", "Homing_Offset",
                           "0x14", "max_position_limit", "52", "velocity_limit", "secondary_id"}) {
    const auto r = t::write_register(*bus, **model, 1, name, 1);
    ASSERT_FALSE(r) << name;
    EXPECT_EQ(r.error().kind, Kind::kSafetyRegister) << name << ": " << r.error().message;
    EXPECT_FALSE(r.error().detail.empty()) << name;
    // The library speaks of the register, never of a front end's commands.
    EXPECT_EQ(r.error().message.find("avaloha"), std::string::npos) << r.error().message;
    EXPECT_EQ(r.error().message.find("--"), std::string::npos) << r.error().message;
  }
  const std::string mode[] = {"operating_mode"};
  EXPECT_EQ(t::read_registers(*bus, **model, 1, mode)->at(0).raw, 3);
  // With the override the write goes through (and is still range-checked).
  const auto forced = t::write_register(*bus, **model, 1, "Operating Mode", 4, {true});
  ASSERT_TRUE(forced) << forced.error().message;
  EXPECT_EQ(t::read_registers(*bus, **model, 1, mode)->at(0).raw, 4);
  EXPECT_FALSE(t::write_register(*bus, **model, 1, "11", 99, {true}));
  // An address inside a register, or past the table, is not a register.
  EXPECT_FALSE(t::resolve_register(**model, "117"));
  EXPECT_FALSE(t::resolve_register(**model, "70000"));
  EXPECT_EQ(t::resolve_register(**model, "0x74")->info->address, 116);
}

TEST_F(DxlToolBus, WritesAreRangeCheckedAndEepromNeedsTorqueOff) {
  auto model = t::probe_model(*bus, 1);
  ASSERT_TRUE(model);
  const auto far = t::write_register(*bus, **model, 1, "goal_position", 5'000'000);
  ASSERT_FALSE(far);
  EXPECT_EQ(far.error().kind, Kind::kOutOfRange) << far.error().message;
  ASSERT_TRUE(t::write_register(*bus, **model, 1, "torque_enable", 1));
  const auto eeprom = t::write_register(*bus, **model, 1, "return_delay_time", 5);
  ASSERT_FALSE(eeprom);
  EXPECT_EQ(eeprom.error().kind, Kind::kTorqueOn) << eeprom.error().message;
  EXPECT_EQ(eeprom.error().id, 1);
  const auto goal = t::write_register(*bus, **model, 1, "goal_position", 2100);
  ASSERT_TRUE(goal) << goal.error().message;
  EXPECT_EQ(goal->value, 2100);
  const std::string names[] = {"goal_position"};
  const auto back = t::read_registers(*bus, **model, 1, names);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->at(0).raw, 2100);
}

TEST_F(DxlToolBus, ScanNamesTheLayoutAndMonitorReadsEveryServo) {
  const auto ids = id_range(1, 10);
  const std::uint32_t bauds[] = {1'000'000};
  std::vector<std::uint32_t> told;
  t::ScanOptions so;
  so.at_baud = [&](std::uint32_t b) { told.push_back(b); };
  const auto r = t::scan(*bus, ids, bauds, so);
  EXPECT_EQ(told, std::vector<std::uint32_t>{1'000'000});
  ASSERT_TRUE(r) << r.error().message;
  ASSERT_EQ(r->servos.size(), 9u);
  EXPECT_EQ(r->servos[2].joint, "shoulder_shadow");
  ASSERT_FALSE(r->layouts.empty());
  EXPECT_EQ(r->layouts[0].layout, "vx300s");
  t::Monitor monitor(id_range(1, 3), false);
  const auto samples = monitor.sample(*bus);
  ASSERT_EQ(samples.size(), 3u);
  for (const auto& s : samples) {
    EXPECT_EQ(s.link, hal::LinkStatus::kOk);
    EXPECT_EQ(s.hardware_error, 0);
  }
}

TEST_F(DxlToolBus, AScanCanBeStoppedBetweenTwoPings) {
  const auto ids = id_range(1, 10);
  const std::uint32_t bauds[] = {1'000'000};
  int pings = 0;
  t::ScanOptions so;
  so.stop = [&] { return ++pings > 3; };
  const auto r = t::scan(*bus, ids, bauds, so);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().kind, Kind::kStopped);
}

TEST_F(DxlToolBus, AServoIsMovedToItsPlaceOnlyWhereNoOtherAnswers) {
  // Servo 9 (an XM430 at 1 Mbps) to ID 8, which answers already: refused, nothing written.
  const auto model = bus->ping(9).model;
  const auto taken = t::move_servo(*bus, {9, 1'000'000}, {8, 1'000'000}, model, 0);
  ASSERT_FALSE(taken);
  EXPECT_EQ(taken.error().kind, Kind::kIdTaken);
  EXPECT_EQ(bus->ping(9).link, hal::LinkStatus::kOk);
  // To ID 20 at 57600 bps with a Return Delay Time of 0: it answers there as the same model.
  const auto moved = t::move_servo(*bus, {9, 1'000'000}, {20, 57'600}, model, 0);
  ASSERT_TRUE(moved) << moved.error().message;
  EXPECT_EQ(bus->baud(), 57'600u);
  const auto ping = bus->ping(20);
  EXPECT_EQ(ping.link, hal::LinkStatus::kOk);
  EXPECT_EQ(ping.model, model);
  ASSERT_EQ(bus->set_baud(1'000'000), hal::PortErrorKind::kNone);
  EXPECT_NE(bus->ping(9).link, hal::LinkStatus::kOk) << "ID 9 is free now";
  // Stopped before its first write, a move leaves the servo as it was.
  const auto stopped = t::move_servo(*bus, {8, 1'000'000}, {21, 1'000'000}, bus->ping(8).model, 0,
                                     [] { return true; });
  ASSERT_FALSE(stopped);
  EXPECT_EQ(stopped.error().kind, Kind::kStopped);
  EXPECT_EQ(bus->ping(8).link, hal::LinkStatus::kOk);
}

TEST_F(DxlToolBus, ARebootedServoIsWaitedForAndASilentOneIsNamed) {
  const auto back = t::reboot_and_wait(*bus, 3);
  ASSERT_TRUE(back) << back.error().message;
  EXPECT_EQ(bus->ping(3).link, hal::LinkStatus::kOk);
  const auto none = t::reboot_and_wait(*bus, 77, std::chrono::milliseconds(300));
  ASSERT_FALSE(none);
  EXPECT_NE(none.error().message.find("77"), std::string::npos) << none.error().message;
}

}  // namespace
}  // namespace avaloha::testing
