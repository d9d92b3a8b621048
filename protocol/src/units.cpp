#include "protocol/units.hpp"

#include <cmath>

namespace avaloha::protocol {
namespace {
constexpr double kRadPerS2PerAccelUnit = 214.577 * 2.0 * kPi / 3600.0;

// Scale from one raw unit to SI; position is special because of its 2048 centre.
double scale(Unit unit) noexcept {
  switch (unit) {
    case Unit::kPosition:
    case Unit::kPositionDelta:
      return kRadPerTick;
    case Unit::kVelocity:
      return kRadPerSecPerVelocityUnit;
    case Unit::kCurrent:
      return kMilliampPerCurrentUnit;
    case Unit::kLoad:
      return 0.1;
    case Unit::kPwm:
      return 100.0 / 885.0;
    case Unit::kVoltage:
      return 0.1;
    case Unit::kTemperature:
      return 1.0;
    case Unit::kReturnDelay:
      return 2e-6;
    case Unit::kWatchdog:
      return 0.020;
    case Unit::kAcceleration:
      return kRadPerS2PerAccelUnit;
    case Unit::kMillisecond:
      return 1e-3;
    case Unit::kNone:
      return 1.0;
  }
  return 1.0;
}
}  // namespace

std::int32_t rad_to_position(double rad) noexcept {
  return static_cast<std::int32_t>(std::lround(rad / kRadPerTick)) + kCenterTick;
}
std::int32_t rad_s_to_velocity(double rad_s) noexcept {
  return static_cast<std::int32_t>(std::lround(rad_s / kRadPerSecPerVelocityUnit));
}
std::int32_t ma_to_current(double ma) noexcept {
  return static_cast<std::int32_t>(std::lround(ma / kMilliampPerCurrentUnit));
}

double to_si(Unit unit, std::int64_t raw) noexcept {
  if (unit == Unit::kPosition) return static_cast<double>(raw - kCenterTick) * kRadPerTick;
  return static_cast<double>(raw) * scale(unit);
}

std::int64_t from_si(Unit unit, double si) noexcept {
  if (unit == Unit::kPosition) return std::llround(si / kRadPerTick) + kCenterTick;
  return std::llround(si / scale(unit));
}

std::string_view si_symbol(Unit unit) noexcept {
  switch (unit) {
    case Unit::kPosition:
    case Unit::kPositionDelta:
      return "rad";
    case Unit::kVelocity:
      return "rad/s";
    case Unit::kCurrent:
      return "mA";
    case Unit::kLoad:
    case Unit::kPwm:
      return "%";
    case Unit::kVoltage:
      return "V";
    case Unit::kTemperature:
      return "degC";
    case Unit::kReturnDelay:
    case Unit::kWatchdog:
    case Unit::kMillisecond:
      return "s";
    case Unit::kAcceleration:
      return "rad/s^2";
    case Unit::kNone:
      return "";
  }
  return "";
}

std::string_view raw_unit_name(Unit unit) noexcept {
  switch (unit) {
    case Unit::kPosition:
      return "pulse (2048 = 0 rad)";
    case Unit::kPositionDelta:
      return "pulse";
    case Unit::kVelocity:
      return "0.229 rpm";
    case Unit::kCurrent:
      return "2.69 mA";
    case Unit::kLoad:
      return "0.1 %";
    case Unit::kPwm:
      return "0.113 %";
    case Unit::kVoltage:
      return "0.1 V";
    case Unit::kTemperature:
      return "degC";
    case Unit::kReturnDelay:
      return "2 us";
    case Unit::kWatchdog:
      return "20 ms";
    case Unit::kAcceleration:
      return "214.577 rev/min^2";
    case Unit::kMillisecond:
      return "ms";
    case Unit::kNone:
      return "";
  }
  return "";
}

}  // namespace avaloha::protocol
