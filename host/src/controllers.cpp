// Hold and replay: the controllers that need no model.
#include "host/controllers.hpp"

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

}  // namespace avaloha::host
