// LeRobot's ACTTemporalEnsembler and action queue (act_lerobot_facts 3), without torch.
#include "host/act/chunking.hpp"

#include <algorithm>
#include <cmath>

namespace avaloha::act {

ActionQueue::ActionQueue(int n_action_steps, int action_dim)
    : dim_(action_dim), rows_(static_cast<std::size_t>(n_action_steps) * action_dim) {}

void ActionQueue::fill(std::span<const float> chunk) noexcept {
  const auto n = std::min<std::size_t>(rows_.size(), chunk.size());
  std::copy_n(chunk.begin(), n, rows_.begin());
  count_ = static_cast<int>(n / static_cast<std::size_t>(dim_));
  next_ = 0;
}

bool ActionQueue::pop(std::span<float> action) noexcept {
  if (empty()) return false;
  std::copy_n(rows_.begin() + static_cast<std::ptrdiff_t>(next_) * dim_, dim_, action.begin());
  ++next_;
  return true;
}

TemporalEnsembler::TemporalEnsembler(double coeff, int chunk_size, int action_dim)
    : chunk_(chunk_size),
      dim_(action_dim),
      w_(static_cast<std::size_t>(chunk_size)),
      cumsum_(static_cast<std::size_t>(chunk_size)),
      avg_(static_cast<std::size_t>(chunk_size) * action_dim),
      counts_(static_cast<std::size_t>(chunk_size)) {
  double s = 0;
  for (int i = 0; i < chunk_size; ++i) {
    w_[i] = std::exp(-coeff * i);
    s += w_[i];
    cumsum_[i] = s;
  }
}

void TemporalEnsembler::update(std::span<const float> chunk, std::span<float> action) noexcept {
  // Rows 0..have_-1 hold averages of earlier chunks for steps t..t+have_-1; the new chunk's row k
  // predicts step t+k. Row k already has counts_[k] predictions: the new one gets weight
  // w[counts_[k]] (it is the newest), the average becomes (avg*cumsum[c-1] + a*w[c]) / cumsum[c].
  for (int k = 0; k < chunk_; ++k) {
    const auto a = chunk.subspan(static_cast<std::size_t>(k) * dim_, dim_);
    double* row = &avg_[static_cast<std::size_t>(k) * dim_];
    if (k < have_) {
      const int c = std::min(counts_[k], chunk_ - 1);
      for (int j = 0; j < dim_; ++j)
        row[j] = (row[j] * cumsum_[c - 1] + a[j] * w_[c]) / cumsum_[c];
      counts_[k] = std::min(counts_[k] + 1, chunk_);
    } else {
      for (int j = 0; j < dim_; ++j)
        row[j] = a[j];
      counts_[k] = 1;
    }
  }
  have_ = chunk_;
  for (int j = 0; j < dim_; ++j)
    action[j] = static_cast<float>(avg_[j]);
  // Pop the first row: shift the rest up.
  std::copy(avg_.begin() + dim_, avg_.end(), avg_.begin());
  std::copy(counts_.begin() + 1, counts_.end(), counts_.begin());
  --have_;
}

}  // namespace avaloha::act
