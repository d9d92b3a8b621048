// The host loop's view of the robot: arms, cameras and a clock, narrow and allocation-free per
// tick. Backends (simulation, Dynamixel, V4L2, monotonic clock) implement these; host/ sees only
// this header.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

namespace avaloha::hal {

inline constexpr int kMaxArmJoints = 8;

// Lifecycle after ros2_control: unconfigured (no comms) -> inactive (comms up, states readable,
// no commands) -> active (torque on, commandable). Each step can fail and say why.
enum class ArmState : std::uint8_t { kUnconfigured, kInactive, kActive, kFaulted };
const char* arm_state_name(ArmState s) noexcept;

enum class IoStatus : std::uint8_t {
  kOk,
  kStale,     // no fresh data this tick (a servo or the link missed); values are the last good ones
  kFault,     // the device reports a fault (servo alert, simulation error): hold and stop
  kNotReady,  // not configured / not active for this call
};
const char* io_status_name(IoStatus s) noexcept;

// One arm's joints in its control order (rad; a gripper normalised 0 closed .. 1 open).
struct JointState {
  int count = 0;
  std::array<double, kMaxArmJoints> position{}, velocity{}, effort{};
  std::int64_t stamp_ns = 0;  // on the loop's clock
  IoStatus status = IoStatus::kNotReady;
};

class Arm {
 public:
  virtual ~Arm() = default;
  virtual std::string_view name() const noexcept = 0;
  virtual int joint_count() const noexcept = 0;
  virtual std::string_view joint_name(int j) const noexcept = 0;
  virtual void limits(int j, double& lower, double& upper) const noexcept = 0;
  // Lifecycle: false with why() set on failure; never called inside a tick.
  virtual bool configure() = 0;
  virtual bool activate() = 0;    // torque on, targets = present positions
  virtual bool deactivate() = 0;  // torque off (hardware) / hold (simulation)
  virtual ArmState state() const noexcept = 0;
  virtual std::string_view why() const noexcept = 0;
  // The tick: bounded, no allocation, no exceptions.
  virtual IoStatus read(JointState& out) noexcept = 0;
  virtual IoStatus write(std::span<const double> targets) noexcept = 0;
  // The device this arm's read and write touch and nothing else does (its serial port), so the
  // loop may exchange it on a thread of its own while other arms exchange theirs. Empty: it
  // shares state with other arms (the simulation's world) and is exchanged on the loop's thread.
  virtual std::string_view io_channel() const noexcept { return {}; }
};

// A frame the camera delivered: rows top-down, RGB8, owned by the camera until the next latest().
struct FrameView {
  const std::uint8_t* rgb = nullptr;
  int width = 0, height = 0;
  std::int64_t stamp_ns = 0;  // capture time on the loop's clock
  std::uint64_t sequence = 0;
};

class Camera {
 public:
  virtual ~Camera() = default;
  virtual std::string_view name() const noexcept = 0;
  virtual int width() const noexcept = 0;
  virtual int height() const noexcept = 0;
  // The newest frame; kStale if none arrived since the last call.
  virtual IoStatus latest(FrameView& out) noexcept = 0;
};

// The loop's time. Hardware: CLOCK_MONOTONIC and a real sleep. Simulation: time moves only when
// the simulation steps, so sleeping until the next tick is stepping the world.
enum class WaitResult : std::uint8_t { kOnTime, kLate, kFailed };
class Clock {
 public:
  virtual ~Clock() = default;
  virtual std::int64_t now_ns() const noexcept = 0;
  // Returns kLate (at once) when the deadline has passed, kFailed when time could not advance.
  virtual WaitResult sleep_until(std::int64_t deadline_ns) noexcept = 0;
  virtual bool simulated() const noexcept = 0;
  // Why the last sleep_until failed, where the clock knows (a simulation that could not step or
  // render); empty otherwise.
  virtual std::string_view why() const noexcept { return {}; }
};

// CLOCK_MONOTONIC with absolute-deadline sleeps (clock_nanosleep TIMER_ABSTIME).
class MonotonicClock final : public Clock {
 public:
  std::int64_t now_ns() const noexcept override;
  WaitResult sleep_until(std::int64_t deadline_ns) noexcept override;
  bool simulated() const noexcept override { return false; }
};

// Virtual time for lockstep over a bus (firmware-sim --physics): sleeping to a deadline moves
// time there at once, because the far side steps when the tick's writes arrive.
class SteppedClock final : public Clock {
 public:
  std::int64_t now_ns() const noexcept override { return now_ns_; }
  WaitResult sleep_until(std::int64_t deadline_ns) noexcept override {
    if (now_ns_ >= deadline_ns) return WaitResult::kLate;
    now_ns_ = deadline_ns;
    return WaitResult::kOnTime;
  }
  bool simulated() const noexcept override { return true; }

 private:
  std::int64_t now_ns_ = 0;
};

}  // namespace avaloha::hal
