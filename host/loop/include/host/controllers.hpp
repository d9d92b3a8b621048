// The simple controllers of the host loop: hold the start pose, and replay recorded joint targets.
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "host/loop.hpp"

namespace avaloha::host {

// Holds every arm at the positions it had when the loop started.
class HoldController final : public Controller {
 public:
  const char* name() const noexcept override { return "hold"; }
  void start(const TickInput& first) override;
  // Holds what the arms were last commanded (the grip's squeeze included), not the start pose.
  void resume(const TickInput& now) noexcept override;
  bool decide(const TickInput& in, Command& out) noexcept override;

 private:
  Command hold_{};
};

// Plays rows of joint targets, one per tick, flattened over the arms in loop order; finished
// after the last row. Rows are checked for width when the loop starts.
class ReplayController final : public Controller {
 public:
  explicit ReplayController(std::vector<std::vector<double>> rows) : rows_(std::move(rows)) {}
  const char* name() const noexcept override { return "replay"; }
  void start(const TickInput& first) override;  // throws std::invalid_argument on a width mismatch
  bool decide(const TickInput& in, Command& out) noexcept override;
  bool finished() const noexcept override { return next_ >= rows_.size(); }

 private:
  std::vector<std::vector<double>> rows_;
  std::vector<int> widths_;
  std::size_t next_ = 0;
};

// Gaze following: one arm (the AV arm) watches points in turn, `ticks_per_point` ticks each,
// through look-at targets the IK stage solves; every other arm holds its start. Finished after
// the last point.
class GazeController final : public Controller {
 public:
  GazeController(int arm, std::vector<std::array<double, 3>> points, int ticks_per_point,
                 double distance);
  const char* name() const noexcept override { return "look_at"; }
  void start(const TickInput& first) override;  // throws std::invalid_argument (bad arm, points)
  bool decide(const TickInput& in, Command& out) noexcept override;
  bool finished() const noexcept override { return tick_ >= total_; }

 private:
  int arm_;
  std::vector<std::array<double, 3>> points_;
  int ticks_per_point_;
  double distance_;
  std::int64_t tick_ = 0, total_ = 0;
  HoldController hold_;
};

// A Cartesian goal at a time: the waypoints of a scripted demonstration.
// A slow sine on every joint about where it started (the bus demo; a smoke test of any backend):
// q = q0 + amplitude * (sin(2 pi f t + j) - sin(j)), so the first command is the present pose.
class WaveController final : public Controller {
 public:
  WaveController(double amplitude, double frequency_hz, double period_s)
      : amplitude_(amplitude), frequency_hz_(frequency_hz), period_s_(period_s) {}
  const char* name() const noexcept override { return "wave"; }
  void start(const TickInput& first) override;
  bool decide(const TickInput& in, Command& out) noexcept override;

 private:
  double amplitude_, frequency_hz_, period_s_;
  Command start_{};
  std::array<int, kMaxArms> joints_{};
};

// A slow sweep of one joint for bring-up: ramp toward `lower` at `step` per tick watching the
// joint's effort; where it exceeds `spike` on two ticks running (or the joint stalls short of the
// goal for `stall_ticks`), that is the end of its free range. Back off by `back_off`, settle, do
// the same toward `upper`, then return to the start. Units are the arm's (rad, and its effort's).
struct SweepParams {
  int arm = 0, joint = 0;
  double lower = 0, upper = 0;  // the range to explore (inside the joint's limits)
  double step = 0.01;           // per tick
  double spike = 1.0;           // effort magnitude that means "met resistance"
  double back_off = 0.0;        // after a spike, settle this far back toward the start
  double reach = 0.002;         // within this of a goal counts as reached
  int settle_ticks = 10, stall_ticks = 100;
};
class SweepController final : public Controller {
 public:
  explicit SweepController(const SweepParams& p) : p_(p) {}
  const char* name() const noexcept override { return "sweep"; }
  void start(const TickInput& first) override;  // throws std::invalid_argument (arm, joint)
  bool decide(const TickInput& in, Command& out) noexcept override;
  bool finished() const noexcept override { return phase_ == Phase::kDone; }
  // Where the joint met resistance going down / up (measured position), if it did.
  std::optional<double> low_stop() const noexcept { return low_stop_; }
  std::optional<double> high_stop() const noexcept { return high_stop_; }
  double start_position() const noexcept { return start_position_; }
  double goal() const noexcept { return goal_; }

 private:
  enum class Phase : std::uint8_t { kDown, kSettleDown, kUp, kSettleUp, kReturn, kDone };
  void enter(Phase p, double target) noexcept;

  SweepParams p_;
  Command hold_{};
  Phase phase_ = Phase::kDown;
  double start_position_ = 0, goal_ = 0, target_ = 0;
  std::optional<double> low_stop_, high_stop_;
  int over_ = 0, at_target_ = 0, settled_ = 0;
};

struct Waypoint {
  double t = 0;  // s from the start
  CartesianTarget target;
};

// Scripted motion: per arm, Cartesian waypoints interpolated in time (position and gripper
// linearly, orientation by slerp, a look-at point linearly), solved by the loop's IK stage. An
// arm without waypoints holds its start. Finished `tail_s` after the last waypoint.
class WaypointController final : public Controller {
 public:
  WaypointController(std::vector<std::vector<Waypoint>> per_arm, double period_s, double tail_s);
  const char* name() const noexcept override { return "scripted"; }
  void start(const TickInput& first) override;  // throws std::invalid_argument (order, arms)
  bool decide(const TickInput& in, Command& out) noexcept override;
  bool finished() const noexcept override { return done_; }
  double duration() const noexcept { return end_; }
  // The target of `arm` at time t (what decide() gives), for planners and tests.
  CartesianTarget at(int arm, double t) const noexcept;

 private:
  std::vector<std::vector<Waypoint>> per_arm_;
  double period_s_, tail_s_, end_ = 0;
  bool done_ = false;
  HoldController hold_;
};

}  // namespace avaloha::host
