// Servo layouts of the AV-ALOHA arms (ViperX-300s, WidowX-250, 7-DoF AV arm) as data.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

namespace avaloha::protocol {

struct ServoSlot {
  std::uint8_t id;
  std::string_view joint;  // e.g. "shoulder_shadow"
  std::uint16_t model;     // model number
  std::uint8_t drive_mode;
  std::uint8_t secondary_id;  // 255 = none; a shadow carries its master's ID
  std::int32_t min_position;
  std::int32_t max_position;
  bool commanded;  // in the per-tick sync write (shadows follow through their Secondary ID)
};

struct ArmLayout {
  std::string_view name;  // "vx300s", "wx250s", "av7", "three_arms"
  std::string_view description;
  std::span<const ServoSlot> servos;
  std::uint8_t baud_register;  // all Interbotix arms: 3 = 1 Mbps
  std::uint8_t return_delay;   // 0
  std::int32_t velocity_limit;
};

std::span<const ArmLayout> all_layouts() noexcept;
const ArmLayout* find_layout(std::string_view name) noexcept;
const ServoSlot* find_slot(const ArmLayout& layout, std::uint8_t id) noexcept;

}  // namespace avaloha::protocol
