// ACT as a host-loop controller: the observation (every arm's joints, the policy's cameras) is
// copied into preallocated buffers and handed to an inference thread; actions come from the chunk
// queue (n_action_steps per inference) or the temporal ensembler. The tick never waits longer
// than its bound; a chunk that misses it is handled by a fixed rule and counted.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "host/act/chunking.hpp"
#include "host/act/policy.hpp"
#include "host/loop.hpp"

namespace avaloha::act {

struct PolicyControllerOptions {
  // How long decide() waits for a requested chunk. In lockstep simulation waiting is free (the
  // world does not move), so it is long and results stay deterministic; on hardware use a
  // fraction of the period.
  std::int64_t wait_ns = 30'000'000'000;
  // Called on the inference thread before and after each inference: tests hold and observe the
  // worker with these instead of guessing how long it takes. Empty in every real run.
  std::function<void()> before_inference, after_inference;
};

struct PolicyCounters {
  std::int64_t inferences = 0;
  std::int64_t late_chunks = 0;     // not ready within wait_ns: the arms held their last command
  std::int64_t stale_skipped = 0;   // actions of a late chunk dropped because their tick had passed
  std::int64_t failures = 0;        // inference threw (the message is in why())
  std::int64_t resumes = 0;         // hand-backs: the queue and the ensembler started afresh
  std::int64_t dropped_chunks = 0;  // chunks from before a hand-back, not played
  std::int64_t last_inference_ns = 0, max_inference_ns = 0, total_inference_ns = 0;
};

class PolicyController final : public host::Controller {
 public:
  // `camera_names` are the loop's cameras in order; every camera of the policy must be among
  // them, and the arms' joints must add up to the policy's state size (std::invalid_argument
  // naming what is missing otherwise).
  PolicyController(const ActPolicy& policy, std::vector<std::string> camera_names,
                   std::vector<int> arm_joints, PolicyControllerOptions options = {});
  ~PolicyController() override;
  PolicyController(const PolicyController&) = delete;
  PolicyController& operator=(const PolicyController&) = delete;

  const char* name() const noexcept override { return "act"; }
  void start(const host::TickInput& first) override;
  bool decide(const host::TickInput& in, host::Command& out) noexcept override;
  // Shared control handed the arms back: the queued chunk is dropped, the ensembler restarts,
  // and a chunk still being computed from an older observation is not played when it comes;
  // the next action comes from an inference on this tick's observation.
  void resume(const host::TickInput& now) noexcept override;

  const PolicyCounters& counters() const noexcept { return counters_; }
  const std::string& why() const noexcept { return why_; }

 private:
  void worker();
  void request(const host::TickInput& in) noexcept;  // copies the observation, wakes the worker
  bool wait_chunk(std::int64_t wait_ns) noexcept;    // true once the requested chunk is in
  // A chunk made from an observation at or after the last hand-back, within wait_ns in all
  // (one made before it is dropped and one asked from `in`): false when none came in time.
  bool current_chunk(const host::TickInput& in) noexcept;
  void emit(std::span<const float> action, host::Command& out) const noexcept;

  const ActPolicy& policy_;
  PolicyControllerOptions options_;
  std::vector<int> camera_index_;  // per policy camera: index into the loop's frames
  std::vector<int> arm_joints_;
  int width_ = 0, height_ = 0, chunk_ = 0, dim_ = 0;
  ActionQueue queue_;
  std::optional<TemporalEnsembler> ensembler_;
  // Observation handed to the worker (written by the loop thread only while the worker is idle).
  std::vector<float> state_;
  std::vector<std::vector<std::uint8_t>> frames_;
  std::vector<float> chunk_buf_, action_;
  std::int64_t requested_tick_ = -1, chunk_tick_ = -1;
  std::int64_t resumed_tick_ = -1;  // chunks from observations before it are not played
  std::mutex mutex_;
  std::condition_variable cv_;
  bool pending_ = false, ready_ = false, quit_ = false;
  std::string why_;
  PolicyCounters counters_;
  std::thread thread_;
};

}  // namespace avaloha::act
