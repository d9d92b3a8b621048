// Hold, replay and gaze: controllers that need no model (gaze leaves its IK to the loop).
#include "host/controllers.hpp"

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

bool HoldController::decide(const TickInput&, Command& out) noexcept {
  out = hold_;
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

}  // namespace avaloha::host
