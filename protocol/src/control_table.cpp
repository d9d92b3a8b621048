#include "protocol/control_table.hpp"

#include <array>
#include <cctype>
#include <charconv>

namespace avaloha::protocol {
namespace {

enum class Kind { kXm540, kXm430, kXl430 };

struct Table {
  std::array<RegisterInfo, 80> regs{};
  std::size_t n = 0;
};

constexpr auto R = Access::kRead;
constexpr auto RW = Access::kReadWrite;
constexpr auto EE = Area::kEeprom;
constexpr auto RAM = Area::kRam;

// One source for the three models; the e-manual pages differ only where `k` is tested.
constexpr Table build(Kind k) {
  Table t;
  auto add = [&t](RegisterInfo r) { t.regs[t.n++] = r; };
  const bool xl = k == Kind::kXl430;
  const bool x540 = k == Kind::kXm540;
  const std::int64_t model = x540 ? 1120 : (xl ? 1060 : 1020);
  const std::int64_t current_limit = x540 ? 2047 : 1193;
  const std::int64_t velocity_limit = x540 ? 128 : (xl ? 265 : 200);
  // EEPROM
  add({"model_number", 0, 2, R, EE, Unit::kNone, false, 0, 65535, model});
  add({"model_information", 2, 4, R, EE, Unit::kNone, false, 0, 0xFFFFFFFF, 0});
  add({"firmware_version", 6, 1, R, EE, Unit::kNone, false, 0, 255, 46});
  add({"id", 7, 1, RW, EE, Unit::kNone, false, 0, 252, 1});
  add({"baud_rate", 8, 1, RW, EE, Unit::kNone, false, 0, 7, 1});
  add({"return_delay_time", 9, 1, RW, EE, Unit::kReturnDelay, false, 0, 254, 250});
  add({"drive_mode", 10, 1, RW, EE, Unit::kNone, false, 0, x540 ? 15 : 13, 0});
  add({"operating_mode", 11, 1, RW, EE, Unit::kNone, false, 0, 16, 3});
  add({"secondary_id", 12, 1, RW, EE, Unit::kNone, false, 0, 255, 255});
  add({"protocol_type", 13, 1, RW, EE, Unit::kNone, false, 1, 2, 2});
  add({"homing_offset", 20, 4, RW, EE, Unit::kPositionDelta, true, -1044479, 1044479, 0});
  add({"moving_threshold", 24, 4, RW, EE, Unit::kVelocity, false, 0, 1023, 10});
  add({"temperature_limit", 31, 1, RW, EE, Unit::kTemperature, false, 0, 100, xl ? 72 : 80});
  add({"max_voltage_limit", 32, 2, RW, EE, Unit::kVoltage, false, xl ? 60 : 95, xl ? 140 : 160,
       xl ? 140 : 160});
  add({"min_voltage_limit", 34, 2, RW, EE, Unit::kVoltage, false, xl ? 60 : 95, xl ? 140 : 160,
       xl ? 60 : 95});
  add({"pwm_limit", 36, 2, RW, EE, Unit::kPwm, false, 0, 885, 885});
  if (!xl) {
    add({"current_limit", 38, 2, RW, EE, Unit::kCurrent, false, 0, current_limit, current_limit});
  }
  add({"velocity_limit", 44, 4, RW, EE, Unit::kVelocity, false, 0, 1023, velocity_limit});
  add({"max_position_limit", 48, 4, RW, EE, Unit::kPosition, false, 0, 4095, 4095});
  add({"min_position_limit", 52, 4, RW, EE, Unit::kPosition, false, 0, 4095, 0});
  if (x540) {
    add({"external_port_mode", 56, 1, RW, EE, Unit::kNone, false, 0, 3, 3, 3});
  }
  add({"startup_configuration", 60, 1, RW, EE, Unit::kNone, false, 0, 3, 0});
  add({"shutdown", 63, 1, RW, EE, Unit::kNone, false, 0, 255, 52});
  // RAM
  add({"torque_enable", 64, 1, RW, RAM, Unit::kNone, false, 0, 1, 0});
  add({"led", 65, 1, RW, RAM, Unit::kNone, false, 0, 1, 0});
  add({"status_return_level", 68, 1, RW, RAM, Unit::kNone, false, 0, 2, 2});
  add({"registered_instruction", 69, 1, R, RAM, Unit::kNone, false, 0, 1, 0});
  add({"hardware_error_status", 70, 1, R, RAM, Unit::kNone, false, 0, 255, 0});
  add({"velocity_i_gain", 76, 2, RW, RAM, Unit::kNone, false, 0, 16383, xl ? 1000 : 1920});
  add({"velocity_p_gain", 78, 2, RW, RAM, Unit::kNone, false, 0, 16383, 100});
  add({"position_d_gain", 80, 2, RW, RAM, Unit::kNone, false, 0, 16383, xl ? 4000 : 0});
  add({"position_i_gain", 82, 2, RW, RAM, Unit::kNone, false, 0, 16383, 0});
  add({"position_p_gain", 84, 2, RW, RAM, Unit::kNone, false, 0, 16383, xl ? 640 : 800});
  add({"feedforward_2nd_gain", 88, 2, RW, RAM, Unit::kNone, false, 0, 16383, 0});
  add({"feedforward_1st_gain", 90, 2, RW, RAM, Unit::kNone, false, 0, 16383, 0});
  add({"bus_watchdog", 98, 1, RW, RAM, Unit::kWatchdog, true, -1, 127, 0});
  add({"goal_pwm", 100, 2, RW, RAM, Unit::kPwm, true, -885, 885, 0});
  if (!xl) {
    add({"goal_current", 102, 2, RW, RAM, Unit::kCurrent, true, -current_limit, current_limit, 0});
  }
  add({"goal_velocity", 104, 4, RW, RAM, Unit::kVelocity, true, -1023, 1023, 0});
  add({"profile_acceleration", 108, 4, RW, RAM, Unit::kAcceleration, false, 0, 32767, 0});
  add({"profile_velocity", 112, 4, RW, RAM, Unit::kVelocity, false, 0, 32767, 0});
  add({"goal_position", 116, 4, RW, RAM, Unit::kPosition, true, -1048575, 1048575, 0});
  add({"realtime_tick", 120, 2, R, RAM, Unit::kMillisecond, false, 0, 32767, 0});
  add({"moving", 122, 1, R, RAM, Unit::kNone, false, 0, 1, 0});
  add({"moving_status", 123, 1, R, RAM, Unit::kNone, false, 0, 255, 0});
  add({"present_pwm", 124, 2, R, RAM, Unit::kPwm, true, -885, 885, 0});
  if (xl) {
    add({"present_load", 126, 2, R, RAM, Unit::kLoad, true, -1000, 1000, 0});
  } else {
    add({"present_current", 126, 2, R, RAM, Unit::kCurrent, true, -current_limit, current_limit,
         0});
  }
  add({"present_velocity", 128, 4, R, RAM, Unit::kVelocity, true, -1023, 1023, 0});
  add({"present_position", 132, 4, R, RAM, Unit::kPosition, true, -2147483647, 2147483647, 0});
  add({"velocity_trajectory", 136, 4, R, RAM, Unit::kVelocity, true, -1023, 1023, 0});
  add({"position_trajectory", 140, 4, R, RAM, Unit::kPosition, true, -2147483647, 2147483647, 0});
  add({"present_input_voltage", 144, 2, R, RAM, Unit::kVoltage, false, 0, 255, 120});
  add({"present_temperature", 146, 1, R, RAM, Unit::kTemperature, false, 0, 255, 30});
  if (!(k == Kind::kXm430)) {
    add({"backup_ready", 147, 1, R, RAM, Unit::kNone, false, 0, 1, 0});
  }
  if (x540) {
    add({"external_port_data", 152, 2, RW, RAM, Unit::kNone, false, 0, 4095, 0, 3});
  }
  add({"indirect_address", 168, 2, RW, RAM, Unit::kNone, false, 64, 661, 224, 28});
  add({"indirect_data", 224, 1, RW, RAM, Unit::kNone, false, 0, 255, 0, 28});
  add({"indirect_address", 578, 2, RW, RAM, Unit::kNone, false, 64, 661, 634, 28});
  add({"indirect_data", 634, 1, RW, RAM, Unit::kNone, false, 0, 255, 0, 28});
  return t;
}

constexpr Table kXm540 = build(Kind::kXm540);
constexpr Table kXm430 = build(Kind::kXm430);
constexpr Table kXl430 = build(Kind::kXl430);

const std::array<ModelInfo, 3> kModels = {{
    {1120, "XM540-W270", {kXm540.regs.data(), kXm540.n}, true},
    {1020, "XM430-W350", {kXm430.regs.data(), kXm430.n}, true},
    {1060, "XL430-W250", {kXl430.regs.data(), kXl430.n}, false},
}};

char normalise(char c) {
  if (c == ' ' || c == '-') return '_';
  return static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
}

bool name_equals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (normalise(a[i]) != normalise(b[i])) return false;
  }
  return true;
}

// Second half of the indirect arrays continues the numbering (29..56).
std::uint8_t first_index(const ModelInfo& model, const RegisterInfo& r) {
  std::uint8_t before = 0;
  for (const auto& o : model.registers) {
    if (&o == &r) break;
    if (o.name == r.name) before = static_cast<std::uint8_t>(before + o.count);
  }
  return before;
}

}  // namespace

std::span<const ModelInfo> all_models() noexcept {
  return kModels;
}

const ModelInfo* find_model(std::uint16_t model_number) noexcept {
  for (const auto& m : kModels) {
    if (m.number == model_number) return &m;
  }
  return nullptr;
}

const ModelInfo* find_model(std::string_view name) noexcept {
  for (const auto& m : kModels) {
    if (name_equals(m.name, name)) return &m;
  }
  return nullptr;
}

std::optional<RegisterRef> find_register(const ModelInfo& model, std::string_view name) noexcept {
  for (const auto& r : model.registers) {
    if (r.count == 1 && name_equals(r.name, name)) return RegisterRef{&r, r.address, 0};
  }
  // Array element: <name>_<1-based index>.
  const auto us = name.rfind('_');
  if (us == std::string_view::npos) return std::nullopt;
  unsigned idx = 0;
  const auto digits = name.substr(us + 1);
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), idx);
  if (ec != std::errc{} || ptr != digits.data() + digits.size() || idx == 0) return std::nullopt;
  const auto base = name.substr(0, us);
  for (const auto& r : model.registers) {
    if (r.count <= 1 || !name_equals(r.name, base)) continue;
    const unsigned first = first_index(model, r);
    if (idx > first && idx <= first + r.count) {
      const unsigned local = idx - first - 1;
      return RegisterRef{&r, static_cast<std::uint16_t>(r.address + local * r.size),
                         static_cast<std::uint8_t>(idx - 1)};
    }
  }
  return std::nullopt;
}

std::optional<RegisterRef> register_at(const ModelInfo& model, std::uint16_t address) noexcept {
  for (const auto& r : model.registers) {
    const unsigned span = unsigned{r.size} * r.count;
    if (address < r.address || address >= r.address + span) continue;
    const unsigned off = address - r.address;
    if (off % r.size != 0) return std::nullopt;
    return RegisterRef{&r, address,
                       static_cast<std::uint8_t>(first_index(model, r) + off / r.size)};
  }
  return std::nullopt;
}

const RegisterInfo* register_covering(const ModelInfo& model, std::uint16_t address) noexcept {
  for (const auto& r : model.registers) {
    if (address >= r.address && address < r.address + unsigned{r.size} * r.count) return &r;
  }
  return nullptr;
}

bool value_in_range(const ModelInfo& model, const RegisterInfo& reg, std::int64_t value) noexcept {
  if (value < reg.min || value > reg.max) return false;
  if (reg.address == reg::kOperatingMode) {
    const bool current_modes = model.has_current_sensing;
    return value == 1 || value == 3 || value == 4 || value == 16 ||
           (current_modes && (value == 0 || value == 5));
  }
  if (reg.address == reg::kBusWatchdog) return value >= 0;  // -1 is a state, not a command
  return true;
}

std::uint16_t table_end(const ModelInfo& model) noexcept {
  unsigned end = 0;
  for (const auto& r : model.registers) {
    end = std::max(end, r.address + unsigned{r.size} * r.count);
  }
  return static_cast<std::uint16_t>(end);
}

std::optional<std::uint32_t> baud_from_register(std::uint8_t value) noexcept {
  static constexpr std::uint32_t kRates[] = {9600,    57600,   115200,  1000000,
                                             2000000, 3000000, 4000000, 4500000};
  if (value >= std::size(kRates)) return std::nullopt;
  return kRates[value];
}

std::optional<std::uint8_t> register_from_baud(std::uint32_t bps) noexcept {
  for (std::uint8_t v = 0; v < 8; ++v) {
    if (baud_from_register(v) == bps) return v;
  }
  return std::nullopt;
}

}  // namespace avaloha::protocol
