// The simulated backend of the HAL: the MuJoCo world as three arms, six rendered cameras and a
// clock that only the simulation advances (sleeping until the next tick = stepping the world and
// rendering every camera for it: lockstep).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "hal/robot.hpp"
#include "sim/renderer.hpp"
#include "sim/world.hpp"

namespace avaloha::sim {

struct SimRobotOptions {
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  bool render = true;  // false: no cameras (physics only)
  int width = 640, height = 480;
  GlBackend gl = GlBackend::kAuto;
  WorldOptions world{};
  double period_s = 0;  // the control period (whole physics steps); 0: the model's 40 ms
};

class SimRobot {
 public:
  explicit SimRobot(const SimRobotOptions& options);  // throws SimError
  ~SimRobot();
  SimRobot(const SimRobot&) = delete;
  SimRobot& operator=(const SimRobot&) = delete;

  std::span<hal::Arm* const> arms() noexcept { return arm_ptrs_; }
  std::span<hal::Camera* const> cameras() noexcept { return camera_ptrs_; }
  hal::Clock& clock() noexcept;
  World& world() noexcept { return world_; }
  double control_period() const noexcept { return world_.control_period(); }
  // Why the last step failed: the physics, or the renderer (empty when it did not).
  const std::string& last_error() const noexcept {
    return render_error_.empty() ? world_.last_error() : render_error_;
  }
  // Fault injection (tests, rehearsing a lost GPU): the render of step `step` (1 = the first
  // step after the start) fails as a renderer's error would.
  void inject_render_fault_at(std::int64_t step) noexcept { render_fault_at_ = step; }
  // The GL backend the cameras are rendered with (kAuto: no cameras).
  GlBackend gl_backend() const noexcept;
  // Wall time spent stepping the physics and rendering the cameras (instruments, not inputs).
  std::int64_t physics_ns() const noexcept { return physics_ns_; }
  std::int64_t render_ns() const noexcept { return render_ns_; }
  std::int64_t steps() const noexcept { return steps_; }

 private:
  class ArmImpl;
  class CameraImpl;
  class ClockImpl;
  bool step_and_render() noexcept;

  World world_;
  std::unique_ptr<Renderer> renderer_;
  std::vector<double> controls_, positions_, velocities_;
  std::vector<std::unique_ptr<ArmImpl>> arm_impls_;
  std::vector<std::unique_ptr<CameraImpl>> camera_impls_;
  std::vector<hal::Arm*> arm_ptrs_;
  std::vector<hal::Camera*> camera_ptrs_;
  std::unique_ptr<ClockImpl> clock_;
  std::int64_t now_ns_ = 0;
  std::uint64_t frame_sequence_ = 0;
  std::int64_t physics_ns_ = 0, render_ns_ = 0, steps_ = 0;
  std::int64_t render_fault_at_ = -1;
  std::string render_error_;
};

}  // namespace avaloha::sim
