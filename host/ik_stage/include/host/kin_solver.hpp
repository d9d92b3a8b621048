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
  // Integral action on pose targets: position servos sag under gravity (and under a load held),
  // so the measured end effector settles short of the goal the IK reached. Each tick the goal
  // given to the IK moves by `gain` x the measured error (only while that error is below 1.5 cm,
  // so a blocked hand or a moving target's lag does not wind it up; leaking 0.5 % a tick; at
  // most 3 cm in all). 0 (default): off.
  void set_position_integral(double gain) noexcept { integral_gain_ = gain; }
  // Manipulators by DLS instead of the paper's cost-function IK (which trades pose accuracy for
  // small joint moves: a scripted grasp needs the pose).
  void set_manipulator_dls(bool on) noexcept { manipulator_dls_ = on; }
  // The AV arm's DLS gains (k_pos = k_ori) and integration step: the paper used 0.9 at 0.04 s
  // in simulation and 0.3 at 0.02 s on the real robot (avaloha_facts.md 5.5). Default 0.9, 0.04.
  void set_av_gains(double gain, double dt);
  // Narrows one joint's range for the IK of a loop arm (the servo's own range is untouched): a
  // scripted grasp keeps the forearm roll near 0, so the solver takes the wrist-pitch branch.
  // Throws std::invalid_argument for an arm without a chain, a bad joint or range.
  void narrow_limits(int arm, int joint, double lower, double upper);
  // The last solve's status for a loop arm (outcome, residuals, limits).
  const kin::IkStatus& last_status(int arm) const noexcept;

 private:
  struct PerArm;
  std::vector<std::unique_ptr<PerArm>> arms_;
  double integral_gain_ = 0;
  bool manipulator_dls_ = false;
};

}  // namespace avaloha::host
