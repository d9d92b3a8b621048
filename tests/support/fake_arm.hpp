// Test helper: an hal::Arm whose lifecycle always succeeds (configure, activate, deactivate),
// with its joints' name and limits given; a test overrides read and write (and io_channel).
#pragma once

#include <string>

#include "hal/robot.hpp"

namespace avaloha::testing {

class FakeArm : public hal::Arm {
 public:
  explicit FakeArm(std::string name, int joints = 1, double lower = -1, double upper = 1,
                   std::string joint = "j")
      : name_(std::move(name)), joint_(std::move(joint)), joints_(joints), lo_(lower), hi_(upper) {}
  std::string_view name() const noexcept override { return name_; }
  int joint_count() const noexcept override { return joints_; }
  std::string_view joint_name(int) const noexcept override { return joint_; }
  void limits(int, double& lo, double& hi) const noexcept override {
    lo = lo_;
    hi = hi_;
  }
  bool configure() override { return true; }
  bool activate() override { return true; }
  bool deactivate() override { return true; }
  hal::ArmState state() const noexcept override { return hal::ArmState::kActive; }
  std::string_view why() const noexcept override { return ""; }

 private:
  std::string name_, joint_;
  int joints_;
  double lo_, hi_;
};

}  // namespace avaloha::testing
