// DAgger's switch between the policy and the demonstrator, on the world's stage.
#include "app/dagger.hpp"

#include <algorithm>
#include <cmath>

namespace avaloha::app {

DaggerController::DaggerController(host::Controller& policy, RecoveringDemo& expert,
                                   const sim::World& world, double period_s, const DaggerRule& rule)
    : policy_(policy), expert_(expert), world_(world), period_s_(period_s), rule_(rule) {}

void DaggerController::start(const host::TickInput& first) {
  policy_.start(first);
  best_ = world_.stage();
  progress_tick_ = first.tick;
  below_since_ = done_since_ = -1;
  expert_on_ = expert_started_ = false;
  counters_ = {};
}

bool DaggerController::decide(const host::TickInput& in, host::Command& out) noexcept {
  tick_ = in.tick;
  const int stage = world_.stage();
  const std::int64_t bound_stall = std::llround(rule_.stall_s / period_s_);
  const std::int64_t bound_lost = std::llround(rule_.lost_s / period_s_);
  if (!expert_on_) {
    if (stage > best_) {
      best_ = stage;
      progress_tick_ = in.tick;
    }
    below_since_ = stage < best_ ? (below_since_ < 0 ? in.tick : below_since_) : -1;
    const bool lost = below_since_ >= 0 && in.tick - below_since_ >= bound_lost;
    const bool stalled = stage < world_.max_stage() && in.tick - progress_tick_ >= bound_stall;
    if (lost || stalled) {
      // The whole robot: the demonstrator's plans move both hands and the camera together.
      // One stage beyond the best the policy reached, after a loss too: handing back at the lost
      // stage lets a policy that drops the object drop it again, for ever (seen with an
      // undertrained one); one up a takeover, and the episode ends in max_stage takeovers.
      goal_ = std::min(best_ + 1, world_.max_stage());
      expert_on_ = true;
      if (expert_started_) {
        expert_.resume(in);
      } else {
        try {
          expert_.start(in);
          expert_started_ = true;
        } catch (const std::exception&) {
          // No plan (the task's planner refused): the policy goes on, tried again a bound on.
          expert_on_ = false;
          progress_tick_ = in.tick;
          below_since_ = -1;
        }
      }
      if (expert_on_) {
        ++counters_.takeovers;
        ++(lost ? counters_.losses : counters_.stalls);
      }
    }
  } else if ((stage >= goal_ && goal_ < world_.max_stage()) || expert_.finished()) {
    // The last stage is the demonstrator's to the end of its plan: the task is then done.
    expert_on_ = false;
    ++counters_.handbacks;
    best_ = std::max(best_, stage);
    progress_tick_ = in.tick;
    below_since_ = -1;
    policy_.resume(in);  // before it decides from this tick's observation
  }
  proposal_ = host::Command{};
  policy_ok_ = policy_.decide(in, proposal_);
  bool ok = policy_ok_;
  if (expert_on_) {
    ++counters_.expert_ticks;
    ok = expert_.decide(in, out);
  } else {
    out = proposal_;
  }
  for (std::size_t a = 0; a < in.arms.size() && a < out.operated.size(); ++a)
    out.operated[a] = expert_on_ ? 1 : 0;
  done_since_ = stage == world_.max_stage() ? (done_since_ < 0 ? in.tick : done_since_) : -1;
  return ok;
}

bool DaggerController::finished() const noexcept {
  return policy_.finished() ||
         (done_since_ >= 0 && static_cast<double>(tick_ - done_since_) * period_s_ >= 1.0);
}

}  // namespace avaloha::app
