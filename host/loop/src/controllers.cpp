// Hold, replay and gaze: controllers that need no model (gaze leaves its IK to the loop).
#include "host/controllers.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace avaloha::host {

void HoldController::start(const TickInput& first) {
  for (std::size_t a = 0; a < first.arms.size(); ++a) {
    hold_.q[a] = first.arms[a].position;
    hold_.valid[a] = true;
  }
}

void HoldController::resume(const TickInput& now) noexcept {
  for (std::size_t a = 0; a < now.arms.size(); ++a) {
    hold_.q[a] = a < now.targets.size() ? now.targets[a] : now.arms[a].position;
    hold_.valid[a] = true;
  }
}

bool HoldController::decide(const TickInput&, Command& out) noexcept {
  out = hold_;
  return true;
}

void WaveController::start(const TickInput& first) {
  for (std::size_t a = 0; a < first.arms.size() && a < start_.q.size(); ++a) {
    start_.q[a] = first.arms[a].position;
    start_.valid[a] = true;
    joints_[a] = first.arms[a].count;
  }
}

bool WaveController::decide(const TickInput& in, Command& out) noexcept {
  constexpr double kTwoPi = 6.283185307179586;
  const double t = static_cast<double>(in.tick) * period_s_;
  out = start_;
  for (std::size_t a = 0; a < start_.q.size(); ++a) {
    if (!start_.valid[a]) continue;
    for (int j = 0; j < joints_[a]; ++j) {
      const auto k = static_cast<std::size_t>(j);
      out.q[a][k] += amplitude_ * (std::sin(kTwoPi * frequency_hz_ * t + j) - std::sin(j));
    }
  }
  return true;
}

void SweepController::start(const TickInput& first) {
  if (p_.arm < 0 || static_cast<std::size_t>(p_.arm) >= first.arms.size() || p_.joint < 0 ||
      p_.joint >= first.arms[static_cast<std::size_t>(p_.arm)].count)
    throw std::invalid_argument("sweep: no joint " + std::to_string(p_.joint) + " on arm " +
                                std::to_string(p_.arm));
  if (!(p_.step > 0) || !(p_.lower < p_.upper))
    throw std::invalid_argument("sweep: needs step > 0 and lower < upper");
  for (std::size_t a = 0; a < first.arms.size() && a < hold_.q.size(); ++a) {
    hold_.q[a] = first.arms[a].position;
    hold_.valid[a] = true;
  }
  start_position_ = goal_ = first.arms[static_cast<std::size_t>(p_.arm)].position[p_.joint];
  enter(Phase::kDown, p_.lower);
}

void SweepController::enter(Phase p, double target) noexcept {
  phase_ = p;
  target_ = target;
  over_ = at_target_ = settled_ = 0;
}

bool SweepController::decide(const TickInput& in, Command& out) noexcept {
  out = hold_;
  const auto& arm = in.arms[static_cast<std::size_t>(p_.arm)];
  const double position = arm.position[static_cast<std::size_t>(p_.joint)];
  const double effort = arm.effort[static_cast<std::size_t>(p_.joint)];
  const bool watching = phase_ == Phase::kDown || phase_ == Phase::kUp;
  const bool settling =
      phase_ == Phase::kSettleDown || phase_ == Phase::kSettleUp || phase_ == Phase::kReturn;
  // What the last goal met: resistance, a stall short of the goal, the goal itself.
  over_ = watching && std::fabs(effort) > p_.spike ? over_ + 1 : 0;
  const bool at_goal = goal_ == target_;
  at_target_ = at_goal ? at_target_ + 1 : 0;
  const bool reached = at_goal && std::fabs(position - target_) < p_.reach;
  const bool stalled = at_target_ > p_.stall_ticks;
  if (watching && (over_ >= 2 || reached || stalled)) {
    const bool down = phase_ == Phase::kDown;
    if (over_ >= 2 || (stalled && !reached)) {
      (down ? low_stop_ : high_stop_) = position;
      const double back = down ? std::min(position + p_.back_off, start_position_)
                               : std::max(position - p_.back_off, start_position_);
      enter(down ? Phase::kSettleDown : Phase::kSettleUp, back);
    } else {
      enter(down ? Phase::kUp : Phase::kReturn,
            down ? p_.upper
                 : std::clamp(start_position_, low_stop_.value_or(p_.lower),
                              high_stop_.value_or(p_.upper)));
    }
  } else if (settling && (reached || stalled) && ++settled_ >= p_.settle_ticks) {
    if (phase_ == Phase::kSettleDown) {
      enter(Phase::kUp, p_.upper);
    } else if (phase_ == Phase::kSettleUp) {
      enter(Phase::kReturn, std::clamp(start_position_, low_stop_.value_or(p_.lower),
                                       high_stop_.value_or(p_.upper)));
    } else {
      phase_ = Phase::kDone;
    }
  }
  if (phase_ != Phase::kDone)
    goal_ = std::fabs(target_ - goal_) <= p_.step ? target_
                                                  : goal_ + (target_ > goal_ ? p_.step : -p_.step);
  out.q[static_cast<std::size_t>(p_.arm)][static_cast<std::size_t>(p_.joint)] = goal_;
  return true;
}

void ReplayController::start(const TickInput& first) {
  int width = 0;
  widths_.clear();
  for (const auto& arm : first.arms) {
    widths_.push_back(arm.count);
    width += arm.count;
  }
  for (std::size_t r = 0; r < rows_.size(); ++r)
    if (static_cast<int>(rows_[r].size()) != width)
      throw std::invalid_argument("replay row " + std::to_string(r + 1) + " has " +
                                  std::to_string(rows_[r].size()) + " values; the arms take " +
                                  std::to_string(width));
  next_ = 0;
}

bool ReplayController::decide(const TickInput&, Command& out) noexcept {
  if (next_ >= rows_.size()) return false;
  const auto& row = rows_[next_++];
  std::size_t k = 0;
  for (std::size_t a = 0; a < widths_.size(); ++a) {
    for (int j = 0; j < widths_[a]; ++j)
      out.q[a][j] = row[k++];
    out.valid[a] = true;
  }
  return true;
}

GazeController::GazeController(int arm, std::vector<std::array<double, 3>> points,
                               int ticks_per_point, double distance)
    : arm_(arm),
      points_(std::move(points)),
      ticks_per_point_(ticks_per_point),
      distance_(distance) {}

void GazeController::start(const TickInput& first) {
  if (arm_ < 0 || arm_ >= static_cast<int>(first.arms.size()))
    throw std::invalid_argument("look_at: no arm " + std::to_string(arm_) + " in the loop");
  if (points_.empty() || ticks_per_point_ <= 0 || !(distance_ > 0))
    throw std::invalid_argument("look_at: give points, ticks_per_point > 0 and distance > 0");
  for (const auto& p : points_)
    for (double v : p)
      if (!std::isfinite(v)) throw std::invalid_argument("look_at: a point is not finite");
  total_ = static_cast<std::int64_t>(points_.size()) * ticks_per_point_;
  tick_ = 0;
  hold_.start(first);
}

bool GazeController::decide(const TickInput& in, Command& out) noexcept {
  hold_.decide(in, out);
  if (tick_ >= total_) return false;
  const auto& p = points_[static_cast<std::size_t>(tick_ / ticks_per_point_)];
  out.valid[arm_] = false;  // the IK stage gives this arm its joints
  CartesianTarget& c = out.cartesian[arm_];
  c.kind = CartesianTarget::Kind::kLookAt;
  c.point = p;
  c.distance = distance_;
  ++tick_;
  return true;
}

WaypointController::WaypointController(std::vector<std::vector<Waypoint>> per_arm, double period_s,
                                       double tail_s)
    : per_arm_(std::move(per_arm)), period_s_(period_s), tail_s_(tail_s) {}

void WaypointController::start(const TickInput& first) {
  if (per_arm_.size() > first.arms.size())
    throw std::invalid_argument("scripted: waypoints for " + std::to_string(per_arm_.size()) +
                                " arms, the loop has " + std::to_string(first.arms.size()));
  if (!(period_s_ > 0)) throw std::invalid_argument("scripted: the period must be > 0");
  end_ = 0;
  for (std::size_t a = 0; a < per_arm_.size(); ++a) {
    const auto& w = per_arm_[a];
    for (std::size_t i = 0; i < w.size(); ++i) {
      if (!std::isfinite(w[i].t) || (i > 0 && w[i].t < w[i - 1].t))
        throw std::invalid_argument("scripted: arm " + std::to_string(a) +
                                    ": waypoint times must be finite and in order");
      if (i > 0 && w[i].target.kind != w[0].target.kind)
        throw std::invalid_argument("scripted: arm " + std::to_string(a) +
                                    ": all waypoints of an arm must be of one kind");
    }
    if (!w.empty()) end_ = std::max(end_, w.back().t);
  }
  done_ = false;
  hold_.start(first);
}

CartesianTarget WaypointController::at(int arm, double t) const noexcept {
  const auto& w = per_arm_[static_cast<std::size_t>(arm)];
  if (w.empty()) return {};
  if (t <= w.front().t) return w.front().target;
  if (t >= w.back().t) return w.back().target;
  std::size_t i = 1;
  while (w[i].t < t)
    ++i;
  const Waypoint& a = w[i - 1];
  const Waypoint& b = w[i];
  const double u = b.t > a.t ? (t - a.t) / (b.t - a.t) : 1.0;
  CartesianTarget c = a.target;
  for (int k = 0; k < 3; ++k) {
    c.position[k] = a.target.position[k] + u * (b.target.position[k] - a.target.position[k]);
    c.point[k] = a.target.point[k] + u * (b.target.point[k] - a.target.point[k]);
  }
  c.distance = a.target.distance + u * (b.target.distance - a.target.distance);
  if (a.target.gripper >= 0 && b.target.gripper >= 0)
    c.gripper = a.target.gripper + u * (b.target.gripper - a.target.gripper);
  // Slerp on unit quaternions (w, x, y, z), the short way round.
  std::array<double, 4> qa = a.target.orientation, qb = b.target.orientation;
  double dot = 0;
  for (int k = 0; k < 4; ++k)
    dot += qa[k] * qb[k];
  if (dot < 0) {
    for (double& v : qb)
      v = -v;
    dot = -dot;
  }
  double wa = 1 - u, wb = u;
  if (dot < 0.9995) {
    const double theta = std::acos(std::min(1.0, dot));
    wa = std::sin((1 - u) * theta) / std::sin(theta);
    wb = std::sin(u * theta) / std::sin(theta);
  }
  double norm = 0;
  for (int k = 0; k < 4; ++k) {
    c.orientation[k] = wa * qa[k] + wb * qb[k];
    norm += c.orientation[k] * c.orientation[k];
  }
  norm = std::sqrt(norm);
  for (double& v : c.orientation)
    v /= norm;
  return c;
}

bool WaypointController::decide(const TickInput& in, Command& out) noexcept {
  hold_.decide(in, out);
  const double t = static_cast<double>(in.tick) * period_s_;
  for (std::size_t a = 0; a < per_arm_.size(); ++a) {
    if (per_arm_[a].empty()) continue;
    out.valid[a] = false;
    out.cartesian[a] = at(static_cast<int>(a), t);
  }
  done_ = t >= end_ + tail_s_;
  return true;
}

}  // namespace avaloha::host
