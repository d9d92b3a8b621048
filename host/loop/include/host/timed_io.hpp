// Decorators that time every read and write of an hal::Arm and every latest() of an hal::Camera
// (and the age of each frame at the tick) into preallocated histograms: the latency bench's probes.
#pragma once

#include <string>

#include "hal/robot.hpp"
#include "host/timing.hpp"

namespace avaloha::host {

class TimedArm final : public hal::Arm {
 public:
  TimedArm(hal::Arm& inner, const hal::Clock& wall) : inner_(inner), wall_(wall) {}
  std::string_view name() const noexcept override { return inner_.name(); }
  int joint_count() const noexcept override { return inner_.joint_count(); }
  std::string_view joint_name(int j) const noexcept override { return inner_.joint_name(j); }
  void limits(int j, double& lower, double& upper) const noexcept override {
    inner_.limits(j, lower, upper);
  }
  bool configure() override { return inner_.configure(); }
  bool activate() override { return inner_.activate(); }
  bool deactivate() override { return inner_.deactivate(); }
  hal::ArmState state() const noexcept override { return inner_.state(); }
  std::string_view why() const noexcept override { return inner_.why(); }
  hal::IoStatus read(hal::JointState& out) noexcept override {
    const auto t0 = wall_.now_ns();
    const auto s = inner_.read(out);
    read_.add(wall_.now_ns() - t0);
    return s;
  }
  hal::IoStatus write(std::span<const double> targets) noexcept override {
    const auto t0 = wall_.now_ns();
    const auto s = inner_.write(targets);
    write_.add(wall_.now_ns() - t0);
    return s;
  }
  std::string_view io_channel() const noexcept override { return inner_.io_channel(); }
  const Histogram& reads() const noexcept { return read_; }
  const Histogram& writes() const noexcept { return write_; }
  hal::Arm& inner() noexcept { return inner_; }

 private:
  hal::Arm& inner_;
  const hal::Clock& wall_;
  Histogram read_, write_;
};

class TimedCamera final : public hal::Camera {
 public:
  // `wall` times the call; `loop_clock` is the clock frame stamps are on (the age at the tick).
  TimedCamera(hal::Camera& inner, const hal::Clock& wall, const hal::Clock& loop_clock)
      : inner_(inner), wall_(wall), loop_clock_(loop_clock) {}
  std::string_view name() const noexcept override { return inner_.name(); }
  int width() const noexcept override { return inner_.width(); }
  int height() const noexcept override { return inner_.height(); }
  hal::IoStatus latest(hal::FrameView& out) noexcept override {
    const auto t0 = wall_.now_ns();
    const auto s = inner_.latest(out);
    latest_.add(wall_.now_ns() - t0);
    if (out.rgb != nullptr)
      age_.add(std::max<std::int64_t>(0, loop_clock_.now_ns() - out.stamp_ns));
    return s;
  }
  const Histogram& calls() const noexcept { return latest_; }
  const Histogram& ages() const noexcept { return age_; }

 private:
  hal::Camera& inner_;
  const hal::Clock& wall_;
  const hal::Clock& loop_clock_;
  Histogram latest_, age_;
};

}  // namespace avaloha::host
