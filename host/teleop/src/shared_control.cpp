// Shared control: per arm, the operator's command while they hold it, the policy's otherwise.
#include "host/shared_control.hpp"

namespace avaloha::host::teleop {

SharedController::SharedController(Controller& policy, TeleopController& op, const TeleopArms& arms)
    : policy_(policy), op_(op), arms_(arms) {}

void SharedController::start(const TickInput& first) {
  op_.start(first);
  policy_.start(first);
  who_ = {};
  was_ = {};
  counters_ = {};
}

bool SharedController::operator_has(int arm) const noexcept {
  const Status& s = op_.status();
  if (arm < 0) return false;
  if (arm == arms_.av) return s.head_engaged;
  for (int k = 0; k < 2; ++k)
    if (arm == arms_.follower[static_cast<std::size_t>(k)])
      return s.hand_engaged[static_cast<std::size_t>(k)];
  return false;
}

bool SharedController::decide(const TickInput& in, Command& out) noexcept {
  op_cmd_ = Command{};
  op_.decide(in, op_cmd_);
  const std::size_t n = std::min<std::size_t>(in.arms.size(), kMaxArms);
  bool handed_back = false, any_operator = false, engaged = false;
  for (std::size_t a = 0; a < n; ++a) {
    who_[a] = operator_has(static_cast<int>(a)) ? Commander::kOperator : Commander::kPolicy;
    if (who_[a] == Commander::kOperator) {
      any_operator = true;
      ++counters_.operator_ticks[a];
      if (was_[a] == Commander::kPolicy) {
        ++counters_.takeovers;
        engaged = true;
      }
    } else if (was_[a] == Commander::kOperator) {
      handed_back = true;
      ++counters_.handbacks;
    }
  }
  was_ = who_;
  // Restarted before it decides: its next action comes from this tick's observation.
  if (handed_back) policy_.resume(in);
  proposal_ = Command{};
  policy_ok_ = policy_.decide(in, proposal_);
  if (!policy_ok_) ++counters_.policy_idle;
  for (std::size_t a = 0; a < n; ++a) {
    const Command& from = who_[a] == Commander::kOperator ? op_cmd_ : proposal_;
    if (who_[a] == Commander::kPolicy && !policy_ok_) continue;  // it holds its last target
    out.q[a] = from.q[a];
    out.valid[a] = from.valid[a];
    out.cartesian[a] = from.cartesian[a];
  }
  for (std::size_t a = 0; a < n; ++a)
    out.operated[a] = who_[a] == Commander::kOperator ? 1 : 0;
  if (any_operator) out.input_ns = op_cmd_.input_ns;
  // The newest message of the tick that engaged (an engage in an older message of the same tick
  // is timed from the newer one: at most one message interval short).
  if (engaged) out.engage_ns = op_cmd_.input_ns;
  // Nothing new from anyone (the policy's chunk late, the operator holding nothing): the
  // watchdog counts it as the policy's own decide would.
  return policy_ok_ || any_operator;
}

}  // namespace avaloha::host::teleop
