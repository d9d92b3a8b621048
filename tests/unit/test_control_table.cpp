// Control tables by name and unit conversion.
#include <gtest/gtest.h>

#include <cmath>

#include "protocol/control_table.hpp"
#include "protocol/units.hpp"

namespace avaloha::protocol {
namespace {

TEST(ControlTable, ModelsByNumberAndName) {
  ASSERT_NE(find_model(1120), nullptr);
  EXPECT_EQ(find_model(1120)->name, "XM540-W270");
  EXPECT_EQ(find_model(1020)->name, "XM430-W350");
  EXPECT_EQ(find_model(1060)->name, "XL430-W250");
  EXPECT_EQ(find_model("xm430-w350"), find_model(1020));
  EXPECT_EQ(find_model(1030), nullptr);
}

TEST(ControlTable, RegistersByNameAnySpelling) {
  const auto& m = *find_model(1120);
  for (auto name : {"goal_position", "Goal Position", "goal-position"}) {
    auto r = find_register(m, name);
    ASSERT_TRUE(r) << name;
    EXPECT_EQ(r->address, 116);
    EXPECT_EQ(r->info->size, 4);
    EXPECT_EQ(r->info->area, Area::kRam);
  }
  auto id = find_register(m, "id");
  ASSERT_TRUE(id);
  EXPECT_EQ(id->info->area, Area::kEeprom);
  EXPECT_FALSE(find_register(m, "no_such_register"));
}

TEST(ControlTable, ModelDifferences) {
  const auto& xl = *find_model(1060);
  EXPECT_FALSE(find_register(xl, "current_limit"));
  EXPECT_FALSE(find_register(xl, "goal_current"));
  ASSERT_TRUE(find_register(xl, "present_load"));
  EXPECT_EQ(find_register(xl, "present_load")->info->unit, Unit::kLoad);
  EXPECT_EQ(find_register(xl, "temperature_limit")->info->default_value, 72);
  const auto& xm540 = *find_model(1120);
  EXPECT_EQ(find_register(xm540, "current_limit")->info->default_value, 2047);
  EXPECT_EQ(find_register(xm540, "velocity_limit")->info->default_value, 128);
  EXPECT_TRUE(find_register(xm540, "external_port_mode_2"));
  EXPECT_FALSE(find_register(*find_model(1020), "external_port_mode_1"));
}

TEST(ControlTable, IndirectArraysContinueNumbering) {
  const auto& m = *find_model(1020);
  EXPECT_EQ(find_register(m, "indirect_address_1")->address, 168);
  EXPECT_EQ(find_register(m, "indirect_address_28")->address, 222);
  EXPECT_EQ(find_register(m, "indirect_address_29")->address, 578);
  EXPECT_EQ(find_register(m, "indirect_data_56")->address, 661);
  EXPECT_FALSE(find_register(m, "indirect_data_57"));
  EXPECT_FALSE(find_register(m, "indirect_data_0"));
  EXPECT_EQ(register_at(m, 634)->index, 28);
  EXPECT_EQ(table_end(m), 662);
}

TEST(ControlTable, RegisterCoveringFindsMiddleBytes) {
  const auto& m = *find_model(1020);
  EXPECT_EQ(register_covering(m, 118)->address, 116);
  EXPECT_EQ(register_covering(m, 14), nullptr);  // gap after protocol_type
  EXPECT_FALSE(register_at(m, 118));
}

TEST(ControlTable, RangesAndOperatingModes) {
  const auto& xm = *find_model(1020);
  const auto& xl = *find_model(1060);
  const auto& mode = *find_register(xm, "operating_mode")->info;
  EXPECT_TRUE(value_in_range(xm, mode, 5));
  EXPECT_FALSE(value_in_range(xm, mode, 2));
  EXPECT_FALSE(value_in_range(xl, *find_register(xl, "operating_mode")->info, 0));
  const auto& id = *find_register(xm, "id")->info;
  EXPECT_TRUE(value_in_range(xm, id, 252));
  EXPECT_FALSE(value_in_range(xm, id, 253));
}

TEST(ControlTable, BaudRegister) {
  EXPECT_EQ(baud_from_register(3), 1000000u);
  EXPECT_EQ(baud_from_register(1), 57600u);
  EXPECT_EQ(register_from_baud(4000000), 6);
  EXPECT_FALSE(register_from_baud(12345));
  EXPECT_FALSE(baud_from_register(8));
}

TEST(Units, PositionCentreAndRoundTrip) {
  EXPECT_DOUBLE_EQ(position_to_rad(2048), 0.0);
  EXPECT_NEAR(position_to_rad(3072), kPi / 2, 1e-12);
  EXPECT_EQ(rad_to_position(-kPi / 2), 1024);
  for (int t = 0; t < 4096; t += 97)
    EXPECT_EQ(rad_to_position(position_to_rad(t)), t);
  EXPECT_DOUBLE_EQ(to_si(Unit::kPosition, 2048), 0.0);
  EXPECT_EQ(from_si(Unit::kPosition, 0.0), 2048);
  EXPECT_DOUBLE_EQ(to_si(Unit::kPositionDelta, 0), 0.0);
}

TEST(Units, VelocityCurrentAndOthers) {
  // Velocity limit 131 on the ViperX is about pi rad/s.
  EXPECT_NEAR(velocity_to_rad_s(131), 3.1416, 2e-3);
  EXPECT_NEAR(velocity_to_rpm(131), 30.0, 0.01);
  EXPECT_EQ(rad_s_to_velocity(velocity_to_rad_s(200)), 200);
  EXPECT_NEAR(current_to_ma(200), 538.0, 1e-9);
  EXPECT_EQ(ma_to_current(538.0), 200);
  EXPECT_NEAR(to_si(Unit::kVoltage, 120), 12.0, 1e-12);
  EXPECT_NEAR(to_si(Unit::kReturnDelay, 250), 500e-6, 1e-15);
  EXPECT_NEAR(to_si(Unit::kPwm, 885), 100.0, 1e-9);
  EXPECT_EQ(si_symbol(Unit::kCurrent), "mA");
}

}  // namespace
}  // namespace avaloha::protocol
