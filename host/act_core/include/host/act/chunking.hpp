// Executing action chunks: LeRobot's queue (n_action_steps of each chunk, then a new inference) and
// its temporal ensembler (every step a new chunk, overlapping predictions averaged with weights
// exp(-m i), i = 0 the oldest). Torch-free, preallocated, no allocation per step.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

namespace avaloha::act {

class ActionQueue {
 public:
  ActionQueue(int n_action_steps, int action_dim);
  bool empty() const noexcept { return next_ >= count_; }
  // Takes the first n_action_steps rows of a chunk (chunk_size x action_dim); the rest is dropped.
  void fill(std::span<const float> chunk) noexcept;
  // The next action; false when empty (time for an inference).
  bool pop(std::span<float> action) noexcept;
  void reset() noexcept { next_ = count_ = 0; }
  int remaining() const noexcept { return count_ - next_; }

 private:
  int dim_;
  std::vector<float> rows_;  // n_action_steps rows
  int next_ = 0, count_ = 0;
};

class TemporalEnsembler {
 public:
  TemporalEnsembler(double coeff, int chunk_size, int action_dim);
  // Folds in the chunk predicted this step and returns this step's action (the running weighted
  // average of every prediction made for it, oldest weighted exp(0)).
  void update(std::span<const float> chunk, std::span<float> action) noexcept;
  void reset() noexcept { have_ = 0; }
  // w_i = exp(-coeff * i), i = 0..chunk-1 (for tests and reports).
  const std::vector<double>& weights() const noexcept { return w_; }

 private:
  int chunk_, dim_;
  std::vector<double> w_, cumsum_;
  std::vector<double> avg_;  // chunk x dim: running averages for the next steps
  std::vector<int> counts_;  // predictions folded into each row so far
  int have_ = 0;             // rows of avg_ in use
};

}  // namespace avaloha::act
