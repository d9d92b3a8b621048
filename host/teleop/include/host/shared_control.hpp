// Shared control: an autonomous controller (the ACT policy, a demonstrator) drives, and the
// operator's teleop controller takes over each arm while they hold it and hands it back; every
// tick says who commanded each arm and what the autonomous controller proposed. hal/ and loop
// interfaces only.
#pragma once

#include <array>
#include <cstdint>

#include "host/loop.hpp"
#include "host/teleop.hpp"

namespace avaloha::host::teleop {

// Who commanded an arm in a tick (the episode's /observations/intervention: 1 = the operator).
enum class Commander : std::uint8_t { kPolicy = 0, kOperator = 1 };

// What a tick of shared control records beside who commanded (Command::operated, set by the
// controller), whoever takes over (an operator, a demonstrator): read by the episode's sink on
// the loop thread after decide().
class ControlRecord {
 public:
  virtual ~ControlRecord() = default;
  // The driving controller's proposal, arm by arm (an arm it left alone: the target it held).
  virtual const Command& proposal() const noexcept = 0;
  virtual bool proposal_valid() const noexcept = 0;
};

struct SharedCounters {
  std::int64_t takeovers = 0, handbacks = 0;  // transitions of any arm
  std::array<std::int64_t, kMaxArms> operator_ticks{};
  std::int64_t policy_idle = 0;  // ticks the autonomous controller had nothing (late chunk)
};

class SharedController final : public Controller, public ControlRecord {
 public:
  // `policy` drives every arm the operator does not hold; `op` (made with TeleopParams::shared)
  // says which it holds. Both outlive this controller.
  SharedController(Controller& policy, TeleopController& op, const TeleopArms& arms);
  const char* name() const noexcept override { return "shared"; }
  void start(const TickInput& first) override;
  // The operator's controller decides first, so a hand-back this tick restarts the policy
  // before it decides from this tick's observation (its first command after the hand-back
  // starts from where the operator left the arm). The policy decides every tick, held or not:
  // what it proposed is recorded, and its inference keeps pace with the robot.
  bool decide(const TickInput& in, Command& out) noexcept override;
  bool finished() const noexcept override { return op_.finished() || policy_.finished(); }

  const std::array<Commander, kMaxArms>& commanders() const noexcept { return who_; }
  const Command& proposal() const noexcept override { return proposal_; }
  bool proposal_valid() const noexcept override { return policy_ok_; }
  const SharedCounters& counters() const noexcept { return counters_; }
  TeleopController& operator_controller() noexcept { return op_; }

 private:
  bool operator_has(int arm) const noexcept;

  Controller& policy_;
  TeleopController& op_;
  TeleopArms arms_;
  Command op_cmd_{}, proposal_{};
  bool policy_ok_ = false;
  std::array<Commander, kMaxArms> who_{}, was_{};
  SharedCounters counters_;
};

}  // namespace avaloha::host::teleop
