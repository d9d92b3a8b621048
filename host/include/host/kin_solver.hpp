// The loop's IK stage on avaloha::kin: DLS for the AV arm (pose and look-at goals, as the paper's
// head tracking), the cost-function IK for the manipulators, each warm-started from the measured
// joints every tick.
#pragma once

#include <memory>
#include <optional>
#include <string_view>
#include <vector>

#include "host/kin/ik.hpp"
#include "host/loop.hpp"

namespace avaloha::host {

class KinSolver final : public CartesianSolver {
 public:
  // One entry per loop arm: which chain it is, or nullopt for an arm the IK does not drive.
  explicit KinSolver(const std::vector<std::optional<kin::ArmId>>& arms);
  // By the loop arms' names (left, right, middle; anything else has no chain).
  static KinSolver for_arm_names(const std::vector<std::string_view>& names);
  KinSolver(KinSolver&&) noexcept;
  ~KinSolver() override;

  bool solve(int arm, const hal::JointState& state, std::span<const double> last_target,
             const CartesianTarget& target, std::span<double> q_out) noexcept override;
  // The last solve's status for a loop arm (outcome, residuals, limits).
  const kin::IkStatus& last_status(int arm) const noexcept;

 private:
  struct PerArm;
  std::vector<std::unique_ptr<PerArm>> arms_;
};

}  // namespace avaloha::host
