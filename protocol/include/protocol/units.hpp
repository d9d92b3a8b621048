// Raw register units of the X series and their conversion to SI; the only place units live.
#pragma once

#include <cstdint>
#include <string_view>

namespace avaloha::protocol {

enum class Unit : std::uint8_t {
  kNone,
  kPosition,       // absolute pulses, 4096 per turn, 2048 = 0 rad
  kPositionDelta,  // pulses, 0 = 0 rad (homing offset, thresholds)
  kVelocity,       // 0.229 rpm
  kCurrent,        // 2.69 mA
  kLoad,           // 0.1 % (XL430 "Present Load")
  kPwm,            // 0.113 % (885 = 100 %)
  kVoltage,        // 0.1 V
  kTemperature,    // 1 degree C
  kReturnDelay,    // 2 us
  kWatchdog,       // 20 ms
  kAcceleration,   // 214.577 rev/min^2
  kMillisecond,    // 1 ms
};

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kRadPerTick = 2.0 * kPi / 4096.0;
inline constexpr std::int32_t kCenterTick = 2048;
inline constexpr double kRpmPerVelocityUnit = 0.229;
inline constexpr double kRadPerSecPerVelocityUnit = kRpmPerVelocityUnit * 2.0 * kPi / 60.0;
inline constexpr double kMilliampPerCurrentUnit = 2.69;

constexpr double position_to_rad(std::int32_t ticks) noexcept {
  return (ticks - kCenterTick) * kRadPerTick;
}
// Rounds to the nearest pulse.
std::int32_t rad_to_position(double rad) noexcept;
constexpr double velocity_to_rad_s(std::int32_t units) noexcept {
  return units * kRadPerSecPerVelocityUnit;
}
constexpr double velocity_to_rpm(std::int32_t units) noexcept {
  return units * kRpmPerVelocityUnit;
}
std::int32_t rad_s_to_velocity(double rad_s) noexcept;
constexpr double current_to_ma(std::int32_t units) noexcept {
  return units * kMilliampPerCurrentUnit;
}
std::int32_t ma_to_current(double ma) noexcept;

// Raw -> SI (rad, rad/s, mA, %, V, degC, s, rad/s^2) and the SI unit's symbol.
double to_si(Unit unit, std::int64_t raw) noexcept;
std::int64_t from_si(Unit unit, double si) noexcept;
std::string_view si_symbol(Unit unit) noexcept;
std::string_view raw_unit_name(Unit unit) noexcept;

}  // namespace avaloha::protocol
