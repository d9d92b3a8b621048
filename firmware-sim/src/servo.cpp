#include "fwsim/servo.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "protocol/packet.hpp"

namespace avaloha::fwsim {

namespace p = avaloha::protocol;
namespace reg = avaloha::protocol::reg;

namespace {
constexpr double kTicksPerTurn = 4096.0;
// One velocity unit (0.229 rpm) in pulses per second.
constexpr double kTicksPerSecPerUnit = 0.229 / 60.0 * kTicksPerTurn;
// One acceleration unit (214.577 rev/min^2) in pulses per second^2.
constexpr double kTicksPerSec2PerUnit = 214.577 / 3600.0 * kTicksPerTurn;
// Stand-ins for "infinite" profile values, and the current model's gains (per pulse of
// following error, per pulse/s of velocity), chosen so a held joint draws tens of mA.
constexpr double kMaxAccel = 200000.0;
constexpr double kCurrentPerErrorTick = 0.6;
constexpr double kCurrentPerTickPerSec = 0.01;
constexpr double kOverloadSeconds = 1.0;
constexpr double kFollowTau = 0.015;  // s, time constant of the shaft behind the profile

bool is_goal(std::uint16_t a) {
  return a == reg::kGoalPwm || a == reg::kGoalCurrent || a == reg::kGoalVelocity ||
         a == reg::kGoalPosition;
}
}  // namespace

Servo::Servo(const p::ModelInfo& model, const ServoSetup& setup) : model_(&model) {
  mem_.assign(p::table_end(model), 0);
  size_at_.assign(mem_.size(), 0);
  signed_at_.assign(mem_.size(), false);
  for (const auto& r : model.registers) {
    for (unsigned i = 0; i < r.count; ++i) {
      size_at_[r.address + i * r.size] = r.size;
      signed_at_[r.address + i * r.size] = r.is_signed;
    }
  }
  load_factory_defaults(false, false);
  load_ram_defaults();
  if (!setup.factory_default) {
    set(reg::kId, setup.id);
    set(reg::kBaudRate, setup.baud_register);
    set(reg::kReturnDelayTime, setup.return_delay);
    set(reg::kDriveMode, setup.drive_mode);
    set(reg::kSecondaryId, setup.secondary_id);
    set(reg::kMinPositionLimit, setup.min_position);
    set(reg::kMaxPositionLimit, setup.max_position);
    set(reg::kVelocityLimit, setup.velocity_limit);
  }
  update_present();
}

std::int32_t Servo::get(std::uint16_t address) const noexcept {
  const auto r = p::register_at(*model_, address);
  if (!r) return 0;
  const auto bytes = std::span<const std::uint8_t>(mem_).subspan(address, r->info->size);
  return r->info->is_signed ? p::get_le_signed(bytes) : static_cast<std::int32_t>(p::get_le(bytes));
}

void Servo::set(std::uint16_t address, std::int32_t value) noexcept {
  const auto r = p::register_at(*model_, address);
  if (!r) return;
  p::put_le(std::span(mem_).subspan(address, r->info->size), static_cast<std::uint32_t>(value));
}

void Servo::load_factory_defaults(bool keep_id, bool keep_baud) {
  const auto id = mem_[reg::kId];
  const auto baud = mem_[reg::kBaudRate];
  for (const auto& r : model_->registers) {
    if (r.area != p::Area::kEeprom) continue;
    for (unsigned i = 0; i < r.count; ++i) {
      p::put_le(std::span(mem_).subspan(r.address + i * r.size, r.size),
                static_cast<std::uint32_t>(r.default_value));
    }
  }
  if (keep_id) mem_[reg::kId] = id;
  if (keep_baud) mem_[reg::kBaudRate] = baud;
}

void Servo::load_ram_defaults() {
  for (const auto& r : model_->registers) {
    if (r.area != p::Area::kRam || !r.writable()) continue;
    for (unsigned i = 0; i < r.count; ++i) {
      std::int64_t v = r.default_value;
      if (r.count > 1 && r.name == "indirect_address") v = r.default_value + i;
      p::put_le(std::span(mem_).subspan(r.address + i * r.size, r.size),
                static_cast<std::uint32_t>(v));
    }
  }
  mem_[reg::kHardwareErrorStatus] = 0;
  mem_[reg::kRegisteredInstruction] = 0;
  set(reg::kGoalPwm, get(36));
  if (model_->has_current_sensing) set(reg::kGoalCurrent, get(reg::kCurrentLimit));
  set(reg::kGoalPosition, reported_position());
  pending_.clear();
  traj_ = pos_;
  vel_ = traj_vel_ = 0.0;
  overload_s_ = 0.0;
}

std::uint8_t Servo::status_error(std::uint8_t code) const noexcept {
  return static_cast<std::uint8_t>(code | (hardware_error() != 0 ? p::kAlertBit : 0));
}

std::uint8_t Servo::read(std::uint16_t address, std::uint16_t length,
                         std::span<std::uint8_t> out) const noexcept {
  if (length == 0 || address + length > mem_.size() || out.size() < length) {
    return static_cast<std::uint8_t>(p::StatusError::kAccessError);
  }
  std::memcpy(out.data(), mem_.data() + address, length);
  return 0;
}

std::uint8_t Servo::check_value(const p::RegisterInfo& r, std::int64_t v) const {
  using E = p::StatusError;
  if (is_goal(r.address) && get(reg::kBusWatchdog) == -1) {
    return static_cast<std::uint8_t>(E::kDataRangeError);  // watchdog tripped: goals locked
  }
  // A goal whose range is set by a limit register (the e-manual: Goal PWM is -PWM Limit(36) ..
  // PWM Limit(36), and so on) answers Data Limit Error (0x06) past it, even where the value is
  // also past the table's widest range: that is what a servo returns, and what clients check.
  const auto limit = [&](std::int64_t lim) {
    return std::llabs(v) > lim ? static_cast<std::uint8_t>(E::kDataLimitError) : std::uint8_t{0};
  };
  switch (r.address) {
    case reg::kGoalPosition:
      if (get(reg::kOperatingMode) == 3 &&
          (v < get(reg::kMinPositionLimit) || v > get(reg::kMaxPositionLimit))) {
        return static_cast<std::uint8_t>(E::kDataLimitError);
      }
      break;
    case reg::kGoalVelocity:
      return limit(get(reg::kVelocityLimit));
    case reg::kGoalCurrent:
      return limit(get(reg::kCurrentLimit));
    case reg::kGoalPwm:
      return limit(get(36));
    default:
      break;
  }
  return p::value_in_range(*model_, r, v) ? std::uint8_t{0}
                                          : static_cast<std::uint8_t>(E::kDataRangeError);
}

std::uint8_t Servo::write(std::uint16_t address, std::span<const std::uint8_t> data,
                          bool via_secondary_id) {
  using E = p::StatusError;
  const std::size_t end = std::size_t{address} + data.size();
  if (data.empty() || end > mem_.size()) return static_cast<std::uint8_t>(E::kAccessError);
  // Validate every register the write touches before changing any.
  for (std::size_t a = address; a < end;) {
    const auto* r = p::register_covering(*model_, static_cast<std::uint16_t>(a));
    if (r == nullptr) return static_cast<std::uint8_t>(E::kAccessError);
    if ((a - r->address) % r->size != 0 || a + r->size > end) {
      return static_cast<std::uint8_t>(E::kDataLengthError);
    }
    if (!r->writable()) return static_cast<std::uint8_t>(E::kAccessError);
    if (r->area == p::Area::kEeprom && (torque_on() || via_secondary_id)) {
      return static_cast<std::uint8_t>(E::kAccessError);
    }
    const auto bytes = data.subspan(a - address, r->size);
    const std::int64_t v = r->is_signed ? p::get_le_signed(bytes) : std::int64_t{p::get_le(bytes)};
    if (const auto e = check_value(*r, v); e != 0) return e;
    if (r->address == reg::kTorqueEnable && v == 1 && hardware_error() != 0) {
      return static_cast<std::uint8_t>(E::kResultFail);  // only a reboot clears a shutdown
    }
    a += r->size;
  }
  std::memcpy(mem_.data() + address, data.data(), data.size());
  for (std::size_t a = address; a < end;) {
    const auto* r = p::register_covering(*model_, static_cast<std::uint16_t>(a));
    on_written(static_cast<std::uint16_t>(a));
    a += r->size;
  }
  return 0;
}

void Servo::on_written(std::uint16_t address) {
  switch (address) {
    case reg::kTorqueEnable:
      if (torque_on()) {
        set(reg::kGoalPosition, reported_position());
        traj_ = pos_;
        vel_ = traj_vel_ = 0.0;
      }
      break;
    case reg::kOperatingMode:
      set(reg::kProfileVelocity, 0);
      set(reg::kProfileAcceleration, 0);
      set(reg::kGoalPwm, get(36));
      if (model_->has_current_sensing) set(reg::kGoalCurrent, get(reg::kCurrentLimit));
      break;
    case reg::kGoalPosition:
      if (mem_[reg::kDriveMode] & 0x04) {
        // Time-based profile: Profile Velocity is the move's duration, Acceleration its ramp.
        const double total = std::max(1.0, static_cast<double>(get(reg::kProfileVelocity))) / 1e3;
        const double ramp = std::min(total / 2, get(reg::kProfileAcceleration) / 1e3);
        const double dist = std::fabs(goal_physical() - traj_);
        time_based_vmax_ = dist / std::max(total - ramp, 1e-3);
        time_based_accel_ = ramp > 0 ? time_based_vmax_ / ramp : kMaxAccel;
      }
      break;
    default:
      break;
  }
}

std::uint8_t Servo::reg_write(std::uint16_t address, std::span<const std::uint8_t> data) {
  // Validate now so that Action cannot fail later.
  std::vector<std::uint8_t> saved(mem_);
  const auto e = write(address, data, false);
  mem_.swap(saved);
  if (e != 0) return e;
  pending_.assign(
      {static_cast<std::uint8_t>(address & 0xFF), static_cast<std::uint8_t>(address >> 8)});
  pending_.insert(pending_.end(), data.begin(), data.end());
  mem_[reg::kRegisteredInstruction] = 1;
  return 0;
}

std::uint8_t Servo::action() {
  if (pending_.size() < 3) return static_cast<std::uint8_t>(p::StatusError::kInstructionError);
  const auto address = static_cast<std::uint16_t>(pending_[0] | (pending_[1] << 8));
  const std::vector<std::uint8_t> data(pending_.begin() + 2, pending_.end());
  pending_.clear();
  mem_[reg::kRegisteredInstruction] = 0;
  return write(address, data, false);
}

void Servo::reboot() {
  load_ram_defaults();
  boot_s_ = kBootSeconds;
}

std::int32_t Servo::homing_offset() const noexcept {
  const std::int32_t h = get(reg::kHomingOffset);
  constexpr int kPositionMode = 3;
  if (get(reg::kOperatingMode) == kPositionMode && (h < -1024 || h > 1024)) return 0;
  return h;
}

std::uint8_t Servo::factory_reset(std::uint8_t option) {
  switch (option) {
    case 0xFF:
      load_factory_defaults(false, false);
      break;
    case 0x01:
      load_factory_defaults(true, false);
      break;
    case 0x02:
      load_factory_defaults(true, true);
      break;
    default:
      return static_cast<std::uint8_t>(p::StatusError::kDataRangeError);
  }
  load_ram_defaults();
  return 0;
}

std::uint8_t Servo::backup(std::uint8_t option) {
  if (torque_on()) return static_cast<std::uint8_t>(p::StatusError::kAccessError);
  if (option == 0x01) {
    backup_ = mem_;
    if (p::register_at(*model_, 147)) mem_[147] = 1;
    return 0;
  }
  if (option == 0x02 && !backup_.empty()) {
    for (const auto& r : model_->registers) {
      if (r.area != p::Area::kEeprom || !r.writable()) continue;
      std::memcpy(mem_.data() + r.address, backup_.data() + r.address, r.size * r.count);
    }
    return 0;
  }
  return static_cast<std::uint8_t>(p::StatusError::kResultFail);
}

double Servo::goal_physical() const noexcept {
  double g = get(reg::kGoalPosition) - homing_offset();
  if (mem_[reg::kDriveMode] & 0x01) g = kTicksPerTurn - g;
  return g;
}

std::int32_t Servo::goal_position() const noexcept {
  return get(reg::kGoalPosition);
}

void Servo::set_shaft(double reported_ticks, double reported_ticks_per_s) noexcept {
  const bool reverse = mem_[reg::kDriveMode] & 0x01;
  const double phys = reported_ticks - homing_offset();
  pos_ = reverse ? kTicksPerTurn - phys : phys;
  vel_ = reverse ? -reported_ticks_per_s : reported_ticks_per_s;
  traj_ = torque_on() ? goal_physical() : pos_;
  traj_vel_ = 0.0;
  update_present();
}

std::int32_t Servo::physical_position() const noexcept {
  return static_cast<std::int32_t>(std::lround(pos_));
}

std::int32_t Servo::reported_position() const noexcept {
  const double phys = (mem_[reg::kDriveMode] & 0x01) ? kTicksPerTurn - pos_ : pos_;
  return static_cast<std::int32_t>(std::lround(phys)) + homing_offset();
}

std::int32_t Servo::present_current() const noexcept {
  return get(reg::kPresentCurrent);
}

void Servo::raise_hardware_error(std::uint8_t bits) {
  mem_[reg::kHardwareErrorStatus] =
      static_cast<std::uint8_t>(mem_[reg::kHardwareErrorStatus] | bits);
  if (bits & mem_[reg::kShutdown]) mem_[reg::kTorqueEnable] = 0;
}

void Servo::move_by_hand(std::int32_t physical_tick) {
  if (torque_on()) return;  // a powered servo holds its position
  pos_ = traj_ = physical_tick;
  vel_ = traj_vel_ = 0.0;
  update_present();
}

void Servo::step(double dt) {
  tick_ms_ = std::fmod(tick_ms_ + dt * 1e3, 32768.0);
  boot_s_ = std::max(0.0, boot_s_ - dt);
  if (external_) return;  // the physics moves the shaft (set_shaft)
  const int mode = get(reg::kOperatingMode);
  const bool reverse = mem_[reg::kDriveMode] & 0x01;
  const double vlimit = std::max(1, get(reg::kVelocityLimit)) * kTicksPerSecPerUnit;
  const double before = pos_;
  if (torque_on()) {
    if (mode == 3 || mode == 4 || mode == 5) {
      double goal = goal_physical();
      double vmax = get(reg::kProfileVelocity) > 0
                        ? get(reg::kProfileVelocity) * kTicksPerSecPerUnit
                        : vlimit;
      double accel = get(reg::kProfileAcceleration) > 0
                         ? get(reg::kProfileAcceleration) * kTicksPerSec2PerUnit
                         : kMaxAccel;
      if (mem_[reg::kDriveMode] & 0x04) {
        vmax = time_based_vmax_ > 0 ? time_based_vmax_ : vlimit;
        accel = time_based_accel_ > 0 ? time_based_accel_ : kMaxAccel;
      }
      vmax = std::min(vmax, vlimit);
      if (mode == 3) goal = std::clamp(goal, 0.0, kTicksPerTurn - 1);
      const double err = goal - traj_;
      // Trapezoid: brake in time, cap at vmax, change velocity by at most accel*dt.
      const double v_brake = std::copysign(std::sqrt(2.0 * accel * std::fabs(err)), err);
      const double v_des = std::clamp(v_brake, -vmax, vmax);
      traj_vel_ += std::clamp(v_des - traj_vel_, -accel * dt, accel * dt);
      const double next = traj_ + traj_vel_ * dt;
      if ((goal - next) * err <= 0.0) {  // would overshoot: settle
        traj_ = goal;
        traj_vel_ = 0.0;
      } else {
        traj_ = next;
      }
    } else {
      double v = 0.0;
      if (mode == 1) {
        v = get(reg::kGoalVelocity) * kTicksPerSecPerUnit * (reverse ? -1 : 1);
      } else {
        // PWM / current: speed proportional to the command, enough for bench checks.
        const double frac =
            mode == 16 ? get(reg::kGoalPwm) / 885.0
                       : get(reg::kGoalCurrent) / std::max(1.0, 1.0 * get(reg::kCurrentLimit));
        v = frac * vlimit * (reverse ? -1 : 1);
      }
      traj_vel_ = std::clamp(v, -vlimit, vlimit);
      traj_ += traj_vel_ * dt;
    }
    // The shaft follows the profile through the position loop: a first-order lag.
    pos_ += (traj_ - pos_) * std::min(1.0, dt / kFollowTau);
  } else {
    traj_ = pos_;
    traj_vel_ = 0.0;
  }
  vel_ = dt > 0 ? (pos_ - before) / dt : 0.0;
  // Bus watchdog: trips when instructions stop arriving while torque is on, then stops.
  const int watchdog = get(reg::kBusWatchdog);
  if (torque_on() && watchdog > 0) {
    watchdog_s_ += dt;
    if (watchdog_s_ > watchdog * 0.020) {
      set(reg::kBusWatchdog, -1);
      set(reg::kGoalPosition, reported_position());
      traj_ = pos_;
      traj_vel_ = 0.0;
    }
  }
  // Overload shutdown: a current pinned at the limit for too long.
  const double current = model_current();
  if (model_->has_current_sensing) {
    const int limit = std::max(1, get(reg::kCurrentLimit));
    if (std::fabs(current) >= limit * 0.95 && torque_on()) {
      overload_s_ += dt;
      if (overload_s_ > kOverloadSeconds) raise_hardware_error(p::hw_error::kOverload);
    } else {
      overload_s_ = 0.0;
    }
  }
  temperature_ += (std::fabs(current) * 2e-4 - (temperature_ - 30.0) * 0.01) * dt;
  if (temperature_ > get(31)) raise_hardware_error(p::hw_error::kOverheating);
}

double Servo::model_current() const noexcept {
  double current = 0.0;
  if (torque_on()) current = kCurrentPerErrorTick * (traj_ - pos_) + kCurrentPerTickPerSec * vel_;
  if (pos_ >= load_.from_tick && pos_ <= load_.to_tick) current += load_.current_units;
  const double limit = model_->has_current_sensing ? get(reg::kCurrentLimit) : 1000;
  return std::clamp(current, -limit, limit);
}

void Servo::update_present() {
  const bool reverse = mem_[reg::kDriveMode] & 0x01;
  const double sign = reverse ? -1.0 : 1.0;
  const double current = sign * model_current();
  const int limit = model_->has_current_sensing ? get(reg::kCurrentLimit) : 1000;
  set(reg::kPresentCurrent, static_cast<std::int32_t>(std::lround(current)));
  set(reg::kPresentPwm, static_cast<std::int32_t>(std::lround(current / std::max(1, limit) * 885)));
  set(reg::kPresentVelocity,
      static_cast<std::int32_t>(std::lround(sign * vel_ / kTicksPerSecPerUnit)));
  set(reg::kPresentPosition, reported_position());
  set(136, static_cast<std::int32_t>(std::lround(sign * traj_vel_ / kTicksPerSecPerUnit)));
  set(140, static_cast<std::int32_t>(std::lround(reverse ? kTicksPerTurn - traj_ : traj_)) +
               homing_offset());
  set(reg::kPresentInputVoltage, 120);
  set(reg::kPresentTemperature, static_cast<std::int32_t>(std::lround(temperature_)));
  set(reg::kRealtimeTick, static_cast<std::int32_t>(tick_ms_));
  const bool moving = std::fabs(vel_) / kTicksPerSecPerUnit > get(24);
  mem_[reg::kMoving] = moving ? 1 : 0;
  mem_[reg::kMovingStatus] = static_cast<std::uint8_t>((moving ? 0x02 : 0x01));
}

}  // namespace avaloha::fwsim
