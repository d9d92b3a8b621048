// The ACT controller: observation hand-off to an inference thread, chunk queue / temporal
// ensembling, and the rule for a late chunk (hold, then drop the actions whose tick has passed).
#include "host/act/policy_controller.hpp"

#include <algorithm>
#include <chrono>
#include <stdexcept>

#include "host/act/train.hpp"

namespace avaloha::act {

PolicyController::PolicyController(const ActPolicy& policy, std::vector<std::string> camera_names,
                                   std::vector<int> arm_joints, PolicyControllerOptions options)
    : policy_(policy),
      options_(options),
      arm_joints_(std::move(arm_joints)),
      queue_(policy.config().n_action_steps, policy.config().action_dim) {
  const auto& c = policy.config();
  width_ = c.image_width;
  height_ = c.image_height;
  chunk_ = c.chunk_size;
  dim_ = c.action_dim;
  for (const auto& cam : c.cameras) {
    const auto it = std::find(camera_names.begin(), camera_names.end(), cam);
    if (it == camera_names.end()) {
      std::string have;
      for (const auto& n : camera_names)
        have += " " + n;
      throw std::invalid_argument("ACT controller: the policy needs camera " + cam +
                                  ", the robot has:" + (have.empty() ? " none" : have));
    }
    camera_index_.push_back(static_cast<int>(it - camera_names.begin()));
  }
  int joints = 0;
  for (int n : arm_joints_)
    joints += n;
  if (joints != c.state_dim || joints != c.action_dim)
    throw std::invalid_argument("ACT controller: the robot has " + std::to_string(joints) +
                                " joints, the policy takes " + std::to_string(c.state_dim) +
                                " and gives " + std::to_string(c.action_dim) +
                                " (3-arm 21, 2-arm 14)");
  if (c.temporal_ensemble_coeff)
    ensembler_.emplace(*c.temporal_ensemble_coeff, c.chunk_size, c.action_dim);
  state_.resize(static_cast<std::size_t>(c.state_dim));
  frames_.assign(c.cameras.size(),
                 std::vector<std::uint8_t>(static_cast<std::size_t>(width_) * height_ * 3));
  chunk_buf_.resize(static_cast<std::size_t>(chunk_) * dim_);
  action_.resize(static_cast<std::size_t>(dim_));
  thread_ = std::thread([this] { worker(); });
}

PolicyController::~PolicyController() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    quit_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void PolicyController::start(const host::TickInput&) {
  queue_.reset();
  if (ensembler_) ensembler_->reset();
}

void PolicyController::worker() {
  std::vector<hal::FrameView> views(frames_.size());
  std::vector<float> chunk;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] { return pending_ || quit_; });
      if (quit_) return;
    }
    if (options_.before_inference) options_.before_inference();
    for (std::size_t i = 0; i < frames_.size(); ++i)
      views[i] = {frames_[i].data(), width_, height_, 0, 0};
    const auto t0 = std::chrono::steady_clock::now();
    bool ok = true;
    try {
      chunk = policy_.predict_chunk(state_, views);
    } catch (const std::exception& e) {
      ok = false;
      std::lock_guard<std::mutex> lock(mutex_);
      why_ = e.what();
    }
    const auto ns =
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - t0)
            .count();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (ok) {
        std::copy(chunk.begin(), chunk.end(), chunk_buf_.begin());
        chunk_tick_ = requested_tick_;
        ready_ = true;
        ++counters_.inferences;
        counters_.last_inference_ns = ns;
        counters_.max_inference_ns = std::max(counters_.max_inference_ns, ns);
        counters_.total_inference_ns += ns;
      } else {
        ++counters_.failures;
      }
      pending_ = false;
    }
    cv_.notify_all();
    if (options_.after_inference) options_.after_inference();
  }
}

void PolicyController::request(const host::TickInput& in) noexcept {
  std::size_t k = 0;
  for (std::size_t a = 0; a < in.arms.size() && a < arm_joints_.size(); ++a)
    for (int j = 0; j < arm_joints_[a] && k < state_.size(); ++j)
      state_[k++] = static_cast<float>(in.arms[a].position[j]);
  for (std::size_t i = 0; i < camera_index_.size(); ++i) {
    const auto idx = static_cast<std::size_t>(camera_index_[i]);
    if (idx >= in.frames.size() || in.frames[idx].rgb == nullptr) continue;  // keeps the last
    const auto& f = in.frames[idx];
    resize_rgb(f.rgb, f.width, f.height, frames_[i].data(), width_, height_);
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    requested_tick_ = in.tick;
    pending_ = true;
    ready_ = false;
  }
  cv_.notify_all();
}

bool PolicyController::wait_chunk(std::int64_t wait_ns) noexcept {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait_for(lock, std::chrono::nanoseconds(wait_ns), [&] { return ready_ || !pending_; });
  if (!ready_) return false;
  ready_ = false;
  return true;
}

void PolicyController::emit(std::span<const float> action, host::Command& out) const noexcept {
  std::size_t k = 0;
  for (std::size_t a = 0; a < arm_joints_.size() && a < out.q.size(); ++a) {
    for (int j = 0; j < arm_joints_[a]; ++j)
      out.q[a][static_cast<std::size_t>(j)] = action[k++];
    out.valid[a] = true;
  }
}

void PolicyController::resume(const host::TickInput& now) noexcept {
  queue_.reset();
  if (ensembler_) ensembler_->reset();
  resumed_tick_ = now.tick;
  ++counters_.resumes;
}

bool PolicyController::current_chunk(const host::TickInput& in) noexcept {
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::nanoseconds(options_.wait_ns);
  // At most twice round: after a dropped chunk the one asked for is from this tick's observation.
  for (int round = 0; round < 2; ++round) {
    bool idle = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (ready_ && chunk_tick_ < resumed_tick_) {
        ready_ = false;  // computed before the hand-back: not played
        ++counters_.dropped_chunks;
      }
      idle = !pending_ && !ready_;
    }
    if (idle) request(in);
    const auto left = std::chrono::duration_cast<std::chrono::nanoseconds>(
                          deadline - std::chrono::steady_clock::now())
                          .count();
    if (!wait_chunk(std::max<std::int64_t>(left, 0))) return false;
    if (chunk_tick_ >= resumed_tick_) return true;
    ++counters_.dropped_chunks;  // it was in flight across the hand-back
  }
  return false;
}

bool PolicyController::decide(const host::TickInput& in, host::Command& out) noexcept {
  // A chunk is being computed, or one waits to be taken (only asked when a new one is wanted:
  // the ticks that play queued actions take no lock).
  auto busy = [&] {
    std::lock_guard<std::mutex> lock(mutex_);
    if (ensembler_ && ready_ && chunk_tick_ != in.tick) ready_ = false;  // too old to fold in
    return pending_ || ready_;
  };
  if (ensembler_) {
    // A new chunk every tick; only one made from this tick's observation can be folded in.
    if (!busy()) request(in);
    if (!wait_chunk(options_.wait_ns) || chunk_tick_ != in.tick) {
      ++counters_.late_chunks;
      return false;  // the loop holds the last targets
    }
    ensembler_->update(chunk_buf_, action_);
  } else {
    if (queue_.empty()) {
      if (!current_chunk(in)) {
        ++counters_.late_chunks;
        return false;
      }
      queue_.fill(chunk_buf_);
      // A chunk that arrives late starts at the row for this tick.
      for (std::int64_t t = chunk_tick_; t < in.tick && queue_.pop(action_); ++t)
        ++counters_.stale_skipped;
      if (queue_.empty()) {
        ++counters_.late_chunks;
        return false;
      }
    }
    queue_.pop(action_);
  }
  emit(action_, out);
  return true;
}

}  // namespace avaloha::act
