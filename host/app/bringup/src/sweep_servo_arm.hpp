// Bring-up's sweep: a servo of the arm as a hal::Arm for host::Loop, with the samples the sweep
// watches (position, current, temperature) and the stop it makes at a current spike.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "hal/dxl_bus.hpp"
#include "hal/robot.hpp"
#include "protocol/control_table.hpp"
#include "protocol/units.hpp"

namespace avaloha::app::bringup_detail {

namespace p = avaloha::protocol;

// One servo of the bring-up as a one-joint hal::Arm, so that the sweep runs in host::Loop like
// every other motion: position in rad (0 at tick 2048), effort = Present Current in mA. A read
// fails the tick (kFault; failure() says which) on a lost link, a hardware alert or a temperature
// over the limit; deactivate() holds where it is with torque on, as the other joints do. It keeps
// every tick's sample (preallocated) and polls the operator's stop between ticks.
class SweepServoArm final : public hal::Arm {
 public:
  struct Sample {
    double t, goal_deg, position_deg, current_ma, temperature_c;
  };
  enum class Failure : std::uint8_t { kNone, kLink, kAlert, kHot };

  SweepServoArm(hal::DxlBus& bus, std::uint8_t id, std::int32_t lo, std::int32_t hi,
                double max_temperature_c, const hal::Clock& clock, const Operator& op,
                std::atomic<bool>& stop, std::size_t capacity)
      : bus_(bus),
        id_(id),
        lo_(lo),
        hi_(hi),
        max_temperature_c_(max_temperature_c),
        clock_(clock),
        op_(op),
        stop_(stop) {
    samples_.reserve(capacity);
  }
  std::string_view name() const noexcept override { return "sweep"; }
  int joint_count() const noexcept override { return 1; }
  std::string_view joint_name(int) const noexcept override { return "swept"; }
  void limits(int, double& lower, double& upper) const noexcept override {
    lower = p::position_to_rad(lo_);
    upper = p::position_to_rad(hi_);
  }
  bool configure() override { return true; }
  bool activate() override { return hold(); }
  bool deactivate() override { return hold(); }
  hal::ArmState state() const noexcept override { return hal::ArmState::kActive; }
  std::string_view why() const noexcept override { return "see failure()"; }

  hal::IoStatus read(hal::JointState& out) noexcept override {
    if (op_.stop_requested()) stop_.store(true);
    // Present Current (126, 2 bytes) .. Present Position (132, 4 bytes).
    const auto rd = retried([&] { return bus_.read(id_, p::reg::kPresentCurrent, 10); });
    if (!rd.link_ok() || rd.data.size() != 10) return fail(Failure::kLink, rd);
    if (rd.alert() || write_alert_) return fail(Failure::kAlert, rd);
    const auto current = p::get_le_signed(rd.data.subspan(0, 2));
    const auto position = p::get_le_signed(rd.data.subspan(6, 4));
    if (reads_++ % 10 == 0) {
      const auto t = retried([&] { return bus_.read(id_, p::reg::kPresentTemperature, 1); });
      if (!t.ok() || t.data.size() != 1) return fail(Failure::kLink, t);
      temperature_ = t.data[0];
    }
    if (t0_ < 0) t0_ = clock_.now_ns();
    out.count = 1;
    out.position[0] = p::position_to_rad(position);
    out.effort[0] = p::current_to_ma(current);
    out.stamp_ns = clock_.now_ns();
    out.status = hal::IoStatus::kOk;
    if (samples_.size() < samples_.capacity())
      samples_.push_back({static_cast<double>(out.stamp_ns - t0_) * 1e-9,
                          p::position_to_rad(goal_) * 180 / p::kPi,
                          p::position_to_rad(position) * 180 / p::kPi, out.effort[0],
                          static_cast<double>(temperature_)});
    if (temperature_ > max_temperature_c_) return fail(Failure::kHot, rd);
    return hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double> targets) noexcept override {
    goal_ = p::rad_to_position(targets[0]);
    const auto w = retried([&] { return bus_.write_value(id_, p::reg::kGoalPosition, 4, goal_); });
    if (!w.link_ok()) return fail(Failure::kLink, w);
    write_alert_ = w.alert();
    return hal::IoStatus::kOk;
  }

  Failure failure() const noexcept { return failure_; }
  // The reply that failed (its link status and id; no data).
  const hal::ServoReply& failed_reply() const noexcept { return failed_; }
  int temperature() const noexcept { return temperature_; }
  std::vector<Sample> take_samples() { return std::move(samples_); }

 private:
  // A lost or garbled reply is tried again (both transactions are idempotent); nothing else.
  template <class Op>
  hal::ServoReply retried(Op&& op) noexcept {
    hal::ServoReply r;
    for (int attempt = 0; attempt < 3; ++attempt) {
      r = op();
      if (r.link != hal::LinkStatus::kTimeout && r.link != hal::LinkStatus::kCorrupt) break;
    }
    return r;
  }
  hal::IoStatus fail(Failure f, const hal::ServoReply& r) noexcept {
    failure_ = f;
    failed_ = r;
    failed_.data = {};
    return hal::IoStatus::kFault;
  }
  bool hold() {
    const auto r = retried([&] { return bus_.read(id_, p::reg::kPresentPosition, 4); });
    if (!r.ok() || r.data.size() != 4) return false;
    goal_ = p::get_le_signed(r.data);
    return bus_.write_value(id_, p::reg::kGoalPosition, 4, goal_).ok();
  }

  hal::DxlBus& bus_;
  std::uint8_t id_;
  std::int32_t lo_, hi_, goal_ = p::kCenterTick;
  double max_temperature_c_;
  const hal::Clock& clock_;
  const Operator& op_;
  std::atomic<bool>& stop_;
  std::vector<Sample> samples_;
  std::int64_t t0_ = -1, reads_ = 0;
  int temperature_ = 0;
  bool write_alert_ = false;
  Failure failure_ = Failure::kNone;
  hal::ServoReply failed_;
};

}  // namespace avaloha::app::bringup_detail
