// One simulated X-series servo: its full control table, access rules and a motion model.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "protocol/control_table.hpp"

namespace avaloha::fwsim {

// Register values a layout sets in EEPROM on top of the model's factory defaults.
struct ServoSetup {
  std::uint8_t id = 1;
  std::uint8_t baud_register = 3;  // 1 Mbps, as Interbotix arms ship
  std::uint8_t return_delay = 0;
  std::uint8_t drive_mode = 0;
  std::uint8_t secondary_id = 255;
  std::int32_t min_position = 0;
  std::int32_t max_position = 4095;
  std::int32_t velocity_limit = 131;
  bool factory_default = false;  // ignore the fields above: ID 1, 57600, RDT 250
};

// An externally applied load (a hand, an end stop): extra current while the shaft is in range.
struct ExternalLoad {
  std::int32_t current_units = 0;  // 2.69 mA units added while in range
  std::int32_t from_tick = 0;      // physical position range, pulses
  std::int32_t to_tick = 4095;
};

class Servo {
 public:
  Servo(const protocol::ModelInfo& model, const ServoSetup& setup);

  const protocol::ModelInfo& model() const noexcept { return *model_; }
  std::uint8_t id() const noexcept { return mem_[protocol::reg::kId]; }
  std::uint8_t secondary_id() const noexcept { return mem_[protocol::reg::kSecondaryId]; }
  std::uint8_t baud_register() const noexcept { return mem_[protocol::reg::kBaudRate]; }
  std::uint8_t status_return_level() const noexcept {
    return mem_[protocol::reg::kStatusReturnLevel];
  }
  // Return Delay Time in microseconds.
  std::uint32_t return_delay_us() const noexcept {
    return 2U * mem_[protocol::reg::kReturnDelayTime];
  }
  bool torque_on() const noexcept { return mem_[protocol::reg::kTorqueEnable] != 0; }
  std::uint8_t hardware_error() const noexcept { return mem_[protocol::reg::kHardwareErrorStatus]; }
  // The Error byte of this servo's status packets (alert bit while a hardware fault persists).
  std::uint8_t status_error(std::uint8_t code) const noexcept;

  // Each returns a protocol::StatusError code (0 = fine). Writes are all-or-nothing.
  std::uint8_t read(std::uint16_t address, std::uint16_t length,
                    std::span<std::uint8_t> out) const noexcept;
  std::uint8_t write(std::uint16_t address, std::span<const std::uint8_t> data,
                     bool via_secondary_id);
  std::uint8_t reg_write(std::uint16_t address, std::span<const std::uint8_t> data);
  std::uint8_t action();
  // Answers nothing while it boots (kBootSeconds), as a real one after a Reboot.
  void reboot();
  bool booting() const noexcept { return boot_s_ > 0.0; }
  // ~0.4 s measured on XC330s (ROBOTIS-GIT/emanual#1698: "they then refuse to reply for about
  // 0.4 seconds while rebooting"); the interbotix SDK waits 1 s.
  static constexpr double kBootSeconds = 0.4;
  std::uint8_t factory_reset(std::uint8_t option);
  std::uint8_t backup(std::uint8_t option);

  // Advances the motion model by dt seconds (motion only; cheap enough for 1 ms substeps).
  void step(double dt);
  // Writes the present-value registers (position, velocity, current, ...) from the model state.
  void update_present();
  // Any instruction on the bus resets the Bus Watchdog timer.
  void note_instruction() noexcept { watchdog_s_ = 0.0; }

  // Faults and bench stand-ins.
  void raise_hardware_error(std::uint8_t bits);
  void set_external_load(const ExternalLoad& load) { load_ = load; }
  // Moves the shaft by hand (torque off), in physical pulses.
  void move_by_hand(std::int32_t physical_tick);

  // Physics drive: an outside model (the MuJoCo world) moves the shaft; the motion model stops.
  void drive_externally(bool on) noexcept { external_ = on; }
  bool driven_externally() const noexcept { return external_; }
  // Goal Position as written (the reported frame, homing offset included).
  std::int32_t goal_position() const noexcept;
  // Puts the shaft at a reported position / velocity (pulses, pulses/s) and updates the present
  // registers; the goal becomes the profile, so Present Current shows the tracking error.
  void set_shaft(double reported_ticks, double reported_ticks_per_s) noexcept;

  std::int32_t physical_position() const noexcept;
  std::int32_t reported_position() const noexcept;
  std::int32_t present_current() const noexcept;

  // A register's value as the control table holds it (the status command's view).
  std::int32_t register_value(std::uint16_t address) const noexcept { return get(address); }

 private:
  std::int32_t get(std::uint16_t address) const noexcept;
  void set(std::uint16_t address, std::int32_t value) noexcept;
  void load_factory_defaults(bool keep_id, bool keep_baud);
  void load_ram_defaults();
  std::uint8_t check_value(const protocol::RegisterInfo& reg, std::int64_t value) const;
  void on_written(std::uint16_t address);
  double goal_physical() const noexcept;
  // Homing Offset as applied: in (single-turn) Position mode only -1024..1024 is honoured, any
  // other value is ignored (e-manual, Homing Offset).
  std::int32_t homing_offset() const noexcept;
  double model_current() const noexcept;  // 2.69 mA units, before the drive-mode sign

  const protocol::ModelInfo* model_;
  std::vector<std::uint8_t> mem_;
  // Per address: size of the register that starts there (0 = none) and whether it is signed,
  // so the motion model's many register accesses cost no table search.
  std::vector<std::uint8_t> size_at_;
  std::vector<bool> signed_at_;
  std::vector<std::uint8_t> backup_;
  std::vector<std::uint8_t> pending_;  // Reg Write: address (2 bytes) + data
  double traj_ = 2048.0;               // profile (Position Trajectory), physical pulses
  double traj_vel_ = 0.0;              // profile velocity, pulses/s
  double pos_ = 2048.0;                // physical shaft angle, pulses; lags the profile
  double vel_ = 0.0;                   // shaft velocity, pulses/s
  double time_based_vmax_ = 0.0;
  double time_based_accel_ = 0.0;
  double overload_s_ = 0.0;
  double watchdog_s_ = 0.0;
  double boot_s_ = 0.0;  // left of the boot after a Reboot
  double temperature_ = 30.0;
  double tick_ms_ = 0.0;
  ExternalLoad load_{};
  bool external_ = false;
};

}  // namespace avaloha::fwsim
