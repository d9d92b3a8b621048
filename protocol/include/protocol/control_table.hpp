// X-series control tables as data (XM540-W270, XM430-W350, XL430-W250): every register by name.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

#include "protocol/units.hpp"

namespace avaloha::protocol {

enum class Access : std::uint8_t { kRead, kReadWrite };
enum class Area : std::uint8_t { kEeprom, kRam };

struct RegisterInfo {
  std::string_view name;  // snake_case, e.g. "goal_position"; arrays take a _N suffix
  std::uint16_t address;
  std::uint8_t size;  // bytes: 1, 2 or 4
  Access access;
  Area area;
  Unit unit;
  bool is_signed;
  std::int64_t min;
  std::int64_t max;
  std::int64_t default_value;
  std::uint8_t count = 1;  // > 1 for arrays (indirect address/data), consecutive, `size` apart

  bool writable() const noexcept { return access == Access::kReadWrite; }
};

struct ModelInfo {
  std::uint16_t number;   // what Ping and address 0 report
  std::string_view name;  // "XM540-W270"
  std::span<const RegisterInfo> registers;
  bool has_current_sensing;  // XL430 reports load (0.1 %) at 126 instead of current
};

// A register resolved by name, including the element of an array register.
struct RegisterRef {
  const RegisterInfo* info = nullptr;
  std::uint16_t address = 0;
  std::uint8_t index = 0;  // array element, 0 for scalars
};

std::span<const ModelInfo> all_models() noexcept;
const ModelInfo* find_model(std::uint16_t model_number) noexcept;
const ModelInfo* find_model(std::string_view name) noexcept;  // case-insensitive, "xm430-w350"

// Accepts "goal_position", "Goal Position", "goal-position"; arrays as "indirect_address_3".
std::optional<RegisterRef> find_register(const ModelInfo& model, std::string_view name) noexcept;
// The register (or array element) that starts at `address`.
std::optional<RegisterRef> register_at(const ModelInfo& model, std::uint16_t address) noexcept;
// The register whose bytes include `address` (for checking writes into the middle of one).
const RegisterInfo* register_covering(const ModelInfo& model, std::uint16_t address) noexcept;

// Range check for a raw value (operating mode accepts only its defined values).
bool value_in_range(const ModelInfo& model, const RegisterInfo& reg, std::int64_t value) noexcept;

// Highest address the table defines + 1.
std::uint16_t table_end(const ModelInfo& model) noexcept;

// Register addresses used across the stack.
namespace reg {
inline constexpr std::uint16_t kModelNumber = 0;
inline constexpr std::uint16_t kFirmwareVersion = 6;
inline constexpr std::uint16_t kId = 7;
inline constexpr std::uint16_t kBaudRate = 8;
inline constexpr std::uint16_t kReturnDelayTime = 9;
inline constexpr std::uint16_t kDriveMode = 10;
inline constexpr std::uint16_t kOperatingMode = 11;
inline constexpr std::uint16_t kSecondaryId = 12;
inline constexpr std::uint16_t kHomingOffset = 20;
inline constexpr std::uint16_t kCurrentLimit = 38;
inline constexpr std::uint16_t kVelocityLimit = 44;
inline constexpr std::uint16_t kMaxPositionLimit = 48;
inline constexpr std::uint16_t kMinPositionLimit = 52;
inline constexpr std::uint16_t kShutdown = 63;
inline constexpr std::uint16_t kTorqueEnable = 64;
inline constexpr std::uint16_t kLed = 65;
inline constexpr std::uint16_t kStatusReturnLevel = 68;
inline constexpr std::uint16_t kRegisteredInstruction = 69;
inline constexpr std::uint16_t kHardwareErrorStatus = 70;
inline constexpr std::uint16_t kBusWatchdog = 98;
inline constexpr std::uint16_t kGoalPwm = 100;
inline constexpr std::uint16_t kGoalCurrent = 102;
inline constexpr std::uint16_t kGoalVelocity = 104;
inline constexpr std::uint16_t kProfileAcceleration = 108;
inline constexpr std::uint16_t kProfileVelocity = 112;
inline constexpr std::uint16_t kGoalPosition = 116;
inline constexpr std::uint16_t kRealtimeTick = 120;
inline constexpr std::uint16_t kMoving = 122;
inline constexpr std::uint16_t kMovingStatus = 123;
inline constexpr std::uint16_t kPresentPwm = 124;
inline constexpr std::uint16_t kPresentCurrent = 126;
inline constexpr std::uint16_t kPresentVelocity = 128;
inline constexpr std::uint16_t kPresentPosition = 132;
inline constexpr std::uint16_t kPresentInputVoltage = 144;
inline constexpr std::uint16_t kPresentTemperature = 146;
}  // namespace reg

// Baud Rate register (8) values.
std::optional<std::uint32_t> baud_from_register(std::uint8_t value) noexcept;
std::optional<std::uint8_t> register_from_baud(std::uint32_t bps) noexcept;
inline constexpr std::uint32_t kFactoryBaud = 57600;
inline constexpr std::uint8_t kFactoryId = 1;

}  // namespace avaloha::protocol
