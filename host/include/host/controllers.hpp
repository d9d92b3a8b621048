// The simple controllers of the host loop: hold the start pose, and replay recorded joint targets.
#pragma once

#include <array>
#include <vector>

#include "host/loop.hpp"

namespace avaloha::host {

// Holds every arm at the positions it had when the loop started.
class HoldController final : public Controller {
 public:
  const char* name() const noexcept override { return "hold"; }
  void start(const TickInput& first) override;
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
