// DAgger in simulation: a driving controller (the ACT policy) runs the task, and the task's
// demonstrator takes the whole robot over when the run stalls or loses a stage, and hands it
// back once the stage is recovered; every tick says who commanded and what the policy proposed.
#pragma once

#include <array>
#include <cstdint>

#include "app/scripted_demo.hpp"
#include "host/loop.hpp"
#include "host/shared_control.hpp"
#include "sim/world.hpp"

namespace avaloha::app {

// When the demonstrator takes over (docs/ACT.md says why these two): no stage progress for
// stall_s while the task is unfinished, or a stage reached and then lost for lost_s (a contact
// flickers for a tick or two when a grip settles). It hands back once the stage is one above
// the best the policy had reached, or when its plan ends; the last stage it keeps to the end of
// its plan, so an episode has at most max_stage takeovers that succeed.
struct DaggerRule {
  double stall_s = 6.0;
  double lost_s = 0.5;
};

struct DaggerCounters {
  std::int64_t takeovers = 0, handbacks = 0, stalls = 0, losses = 0;
  std::int64_t expert_ticks = 0;
};

class DaggerController final : public host::Controller, public host::teleop::ControlRecord {
 public:
  // All three outlive this controller.
  DaggerController(host::Controller& policy, RecoveringDemo& expert, const sim::World& world,
                   double period_s, const DaggerRule& rule);
  const char* name() const noexcept override { return "dagger"; }
  void start(const host::TickInput& first) override;
  bool decide(const host::TickInput& in, host::Command& out) noexcept override;
  // The policy's own end, or the task done and held for a second.
  bool finished() const noexcept override;

  const host::Command& proposal() const noexcept override { return proposal_; }
  bool proposal_valid() const noexcept override { return policy_ok_; }
  const DaggerCounters& counters() const noexcept { return counters_; }

 private:
  host::Controller& policy_;
  RecoveringDemo& expert_;
  const sim::World& world_;
  double period_s_;
  DaggerRule rule_;
  host::Command proposal_{};
  bool policy_ok_ = false, expert_on_ = false, expert_started_ = false;
  int best_ = 0, goal_ = 0;
  std::int64_t progress_tick_ = 0, below_since_ = -1, done_since_ = -1, tick_ = 0;
  DaggerCounters counters_;
};

}  // namespace avaloha::app
