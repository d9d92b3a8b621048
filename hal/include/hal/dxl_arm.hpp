// The Dynamixel backend of hal::Arm: one arm on one bus, joints <-> servos (shadows, calibration
// offsets and directions, gripper normalised 0 closed .. 1 open, the AV arm's pan joint).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "hal/dxl_bus.hpp"
#include "hal/robot.hpp"
#include "protocol/arm_layout.hpp"

namespace avaloha::hal {

// joint = direction * servo_angle + offset, servo_angle = (ticks - 2048) * 2 pi / 4096.
struct JointCalibration {
  double offset = 0.0;  // rad
  int direction = 1;    // +1 or -1
  // Narrower servo limits (ticks, the servo's Min/Max Position Limit frame) found at bring-up, e.g.
  // where a range sweep met the bracket; the layout's limits when absent.
  std::optional<std::int32_t> min_position, max_position;
};

// The gripper servo's angles (rad) at fully open and fully closed; g = (x - close)/(open - close).
struct GripperCalibration {
  double open = 0.0;
  double close = 0.0;
};

struct ArmCalibration {
  std::string layout;  // vx300s, wx250s, av7
  std::string arm;     // the bus it was made for (robot_description.hpp); empty: not said
  std::vector<std::pair<std::string, JointCalibration>> joints;  // by joint name; others: identity
  std::optional<GripperCalibration> gripper;                     // the joint named "gripper"
};

// The calibration the original system uses for an arm or bus of the robot description: identity
// joints, its gripper constants (protocol/robot_description.hpp).
std::optional<ArmCalibration> default_calibration(std::string_view bus_name);
// Reads a calibration JSON file; throws std::runtime_error naming the file and the field.
ArmCalibration load_calibration(const std::string& path);
// The same from a file's text; errors begin with `where`.
ArmCalibration calibration_from_text(const std::string& text, const std::string& where);
std::string calibration_json(const ArmCalibration& c);

// Joint values <-> servo ticks for the commanded servos of a layout, in control order.
class JointMap {
 public:
  // Throws std::invalid_argument for an unknown layout, joint name or a gripper without constants.
  explicit JointMap(const ArmCalibration& calibration);
  int size() const noexcept { return static_cast<int>(ids_.size()); }
  std::uint8_t id(int j) const noexcept { return ids_[j]; }
  std::string_view joint_name(int j) const noexcept { return slots_[j]->joint; }
  bool is_gripper(int j) const noexcept { return gripper_index_ == j; }
  const protocol::ArmLayout& layout() const noexcept { return *layout_; }
  const protocol::ServoSlot& slot(int j) const noexcept { return *slots_[j]; }
  double to_joint(int j, std::int32_t ticks) const noexcept;
  double velocity_to_joint(int j, std::int32_t units) const noexcept;
  // The servo limits in ticks: the layout's, narrowed by the calibration.
  std::int32_t min_ticks(int j) const noexcept { return min_ticks_[j]; }
  std::int32_t max_ticks(int j) const noexcept { return max_ticks_[j]; }
  // Nearest tick, clamped to the servo's position limits.
  std::int32_t to_ticks(int j, double value) const noexcept;
  // Unrounded, unclamped: where a model of the servo (firmware-sim's physics) puts the shaft.
  double to_ticks_exact(int j, double value) const noexcept;
  double velocity_to_ticks(int j, double joint_velocity) const noexcept;  // pulses/s
  // The joint range the servo limits allow (gripper: 0..1).
  void limits(int j, double& lower, double& upper) const noexcept;
  // Narrows joint j's tick limits to lo..hi (what the servo's own limit registers hold); false,
  // unchanged, when that leaves no range.
  bool narrow_ticks(int j, std::int32_t lo, std::int32_t hi) noexcept;

 private:
  double servo_angle(int j, double value) const noexcept;
  const protocol::ArmLayout* layout_ = nullptr;
  std::vector<std::uint8_t> ids_;
  std::vector<const protocol::ServoSlot*> slots_;
  std::vector<JointCalibration> cal_;
  std::vector<std::int32_t> min_ticks_, max_ticks_;  // the layout's, narrowed by calibration
  GripperCalibration gripper_{};
  int gripper_index_ = -1;
};

struct DxlArmConfig {
  std::string name;  // as the loop and the recorder call it: left, right, middle
  BusConfig bus;
  ArmCalibration calibration;
  bool commanded = true;  // false: a leader arm, read only, torque stays off
  int ping_rounds = 3;    // configure: tries per servo before it is declared missing
  // Tries of each other set-up exchange (configure, activate, deactivate) while its reply is
  // lost or garbled: one lost reply on a loaded bus is not a broken arm. A servo's refusal is
  // its answer and is not asked again. Register writes are idempotent, so a retry is safe.
  int setup_attempts = 3;
  int shadow_tolerance_ticks = 20;  // configure: a shadow further than this from its master
  // The loop's clock, for JointState::stamp_ns (the moment the read's replies were in); nullptr:
  // CLOCK_MONOTONIC. It must outlive the arm.
  const Clock* clock = nullptr;
  // The servos' own Bus Watchdog (register 98) on a commanded arm: armed with the first command
  // after activation, so that a host that dies, hangs or loses its USB leaves the arm stopped by
  // its servos this long after the last instruction; cleared at activation (a trip left by a
  // host that died locks the goals) and at deactivation. Rounded up to the register's 20 ms,
  // at most 2540 ms; 0: not armed (firmware-sim in lockstep, where time on the servos' side is
  // not the simulation's). Several control periods: any instruction on the bus feeds it.
  int bus_watchdog_ms = 200;
};

class DxlArm final : public Arm {
 public:
  explicit DxlArm(DxlArmConfig config);  // throws std::invalid_argument (see JointMap)
  std::string_view name() const noexcept override { return config_.name; }
  int joint_count() const noexcept override { return map_.size(); }
  std::string_view joint_name(int j) const noexcept override { return map_.joint_name(j); }
  void limits(int j, double& lower, double& upper) const noexcept override {
    map_.limits(j, lower, upper);
  }
  // The loop's clock for the states' stamps (see DxlArmConfig::clock); before the loop starts.
  void set_clock(const Clock* clock) noexcept { config_.clock = clock; }
  // Opens the port, pings every servo of the layout (shadows too), checks models and that each
  // shadow sits with its master, sets the operating modes (torque off).
  bool configure() override;
  // Goal = present position for every joint, then torque on: activation never moves the arm.
  bool activate() override;
  bool deactivate() override;  // torque off; safe to call in any state
  ArmState state() const noexcept override { return state_; }
  std::string_view why() const noexcept override;

  // One fast sync read; a servo that misses keeps its last value and makes the read kStale.
  IoStatus read(JointState& out) noexcept override;
  // One sync write of Goal Position (no reply); the first after activation also arms the Bus
  // Watchdog (one more sync write).
  IoStatus write(std::span<const double> targets) noexcept override;
  // The Bus Watchdog value written (20 ms units; 0: off).
  int bus_watchdog_units() const noexcept;
  // Its port: one bus per arm, so arms on different ports are exchanged concurrently.
  std::string_view io_channel() const noexcept override { return config_.bus.path; }

  const DxlBus* bus() const noexcept { return bus_ ? &*bus_ : nullptr; }
  // Time on the wire (10 bits a byte at the bus baud) of one tick's read (request + every reply)
  // and write: the floor a bus round trip is compared with. 0 before configure().
  std::int64_t read_wire_ns() const noexcept;
  std::int64_t write_wire_ns() const noexcept;
  const JointMap& map() const noexcept { return map_; }

 private:
  bool fail(std::string why);
  bool write_all(std::uint16_t address, std::uint8_t size, std::int32_t value);
  ServoReply setup_read(std::uint8_t id, std::uint16_t address, std::uint16_t length);
  ServoReply setup_write(std::uint8_t id, std::uint16_t address, std::uint8_t size,
                         std::int32_t value);

  DxlArmConfig config_;
  JointMap map_;
  std::optional<DxlBus> bus_;
  std::optional<ReadGroup> read_group_;
  std::optional<WriteGroup> write_group_, watchdog_group_;
  bool arm_watchdog_ = false;  // with the next write
  std::array<std::int32_t, kMaxArmJoints> ticks_{}, velocity_{}, current_{};
  std::array<bool, kMaxArmJoints> seen_{};
  ArmState state_ = ArmState::kUnconfigured;
  std::string why_;
  std::array<char, 192> tick_why_{};  // set inside the tick without allocating
};

}  // namespace avaloha::hal
