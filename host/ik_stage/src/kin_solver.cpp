// The IK stage: Cartesian targets to joints with the arms' kinematic chains.
#include "host/kin_solver.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace avaloha::host {

struct KinSolver::PerArm {
  PerArm(kin::ArmId id, const kin::ChainSpec& spec, const kin::DlsParams& dls_params = {})
      : arm(id), chain(spec), dls(chain, dls_params), grad(chain) {}
  explicit PerArm(kin::ArmId id) : PerArm(id, kin::builtin_chain_spec(id)) {}
  kin::ArmId arm;
  kin::Chain chain;
  kin::DlsIk dls;
  kin::GradIk grad;
  // A look-at goal is placed once per point, from where the camera is when the point arrives
  // (re-deriving it from the moving camera every tick lets it wander round the sphere).
  bool have_goal = false;
  std::array<double, 3> point{};
  double distance = 0;
  kin::Pose goal;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // integral action (set_position_integral)
  kin::IkStatus last;
  kin::ChainSpec narrowed = kin::builtin_chain_spec(arm);
};

KinSolver::KinSolver(const std::vector<std::optional<kin::ArmId>>& arms) {
  for (const auto& a : arms)
    arms_.push_back(a ? std::make_unique<PerArm>(*a) : nullptr);
}

void KinSolver::set_av_gains(double gain, double dt) {
  if (!(gain > 0 && gain <= 1) || !(dt > 0))
    throw std::invalid_argument("set_av_gains: gain must be in (0, 1] and dt > 0");
  for (auto& a : arms_) {
    if (!a || a->arm != kin::ArmId::kMiddle) continue;
    kin::DlsParams p;
    p.k_pos = p.k_ori = gain;
    p.dt = dt;
    auto next = std::make_unique<PerArm>(a->arm, a->narrowed, p);
    next->narrowed = a->narrowed;
    a = std::move(next);
  }
}

void KinSolver::narrow_limits(int arm, int joint, double lower, double upper) {
  if (arm < 0 || arm >= static_cast<int>(arms_.size()) || !arms_[arm])
    throw std::invalid_argument("narrow_limits: loop arm " + std::to_string(arm) + " has no chain");
  kin::ChainSpec spec = arms_[arm]->narrowed;
  if (joint < 0 || joint >= spec.dof || !(lower < upper))
    throw std::invalid_argument("narrow_limits: bad joint or range");
  spec.joints[joint].lower = std::max(spec.joints[joint].lower, lower);
  spec.joints[joint].upper = std::min(spec.joints[joint].upper, upper);
  auto next = std::make_unique<PerArm>(arms_[arm]->arm, spec);
  next->narrowed = spec;
  arms_[arm] = std::move(next);
}

KinSolver KinSolver::for_arm_names(const std::vector<std::string_view>& names) {
  std::vector<std::optional<kin::ArmId>> ids;
  for (auto n : names)
    ids.push_back(kin::parse_arm(n));
  return KinSolver(ids);
}

KinSolver::KinSolver(KinSolver&&) noexcept = default;
KinSolver::~KinSolver() = default;

const kin::IkStatus& KinSolver::last_status(int arm) const noexcept {
  static const kin::IkStatus none{};
  if (arm < 0 || arm >= static_cast<int>(arms_.size()) || !arms_[arm]) return none;
  return arms_[arm]->last;
}

bool KinSolver::solve(int arm, const hal::JointState& state, std::span<const double> last_target,
                      const CartesianTarget& target, std::span<double> q_out) noexcept {
  if (arm < 0 || arm >= static_cast<int>(arms_.size()) || !arms_[arm]) return false;
  PerArm& p = *arms_[arm];
  const int dof = p.chain.dof();
  if (state.count < dof || static_cast<int>(q_out.size()) < dof) return false;
  kin::JointVector q(dof), q_cmd(dof);
  for (int j = 0; j < dof; ++j)
    q[j] = state.position[j];
  kin::IkStatus st;
  if (target.kind == CartesianTarget::Kind::kLookAt) {
    if (!p.have_goal || target.point != p.point || target.distance != p.distance) {
      const auto goal = kin::look_at(
          p.chain.fk(q, p.chain.ee_frame()),
          Eigen::Vector3d(target.point[0], target.point[1], target.point[2]), target.distance);
      if (!goal) return false;
      p.goal = *goal;
      p.point = target.point;
      p.distance = target.distance;
      p.have_goal = true;
    }
    st = p.dls.solve(p.goal, q, q_cmd);
  } else if (target.kind == CartesianTarget::Kind::kPose) {
    const auto& o = target.orientation;
    const double norm = std::sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + o[3] * o[3]);
    if (!(norm > 0.5 && norm < 1.5)) return false;  // not a unit quaternion (or NaN)
    kin::Pose goal =
        kin::pose_from(Eigen::Vector3d(target.position[0], target.position[1], target.position[2]),
                       Eigen::Quaterniond(o[0] / norm, o[1] / norm, o[2] / norm, o[3] / norm));
    p.have_goal = false;
    if (integral_gain_ > 0) {
      const Eigen::Vector3d error = goal.pos - p.chain.fk(q, p.chain.ee_frame()).pos;
      // Only a small error is sag; a large one is a hand blocked by contact (or a moving
      // target's lag), which must not wind the integral up. It leaks, so an old offset fades.
      p.offset *= 0.995;
      if (error.norm() < 0.015) p.offset += integral_gain_ * error;
      if (p.offset.norm() > 0.03) p.offset *= 0.03 / p.offset.norm();
      goal.pos += p.offset;
    }
    st = p.arm == kin::ArmId::kMiddle || manipulator_dls_ ? p.dls.solve(goal, q, q_cmd)
                                                          : p.grad.solve(goal, q, q_cmd);
  } else {
    return false;
  }
  p.last = st;
  if (st.outcome == kin::IkOutcome::kRejected) return false;
  for (int j = 0; j < dof; ++j)
    q_out[j] = q_cmd[j];
  // A manipulator's gripper is the loop arm's joint after the chain's.
  for (int j = dof; j < static_cast<int>(q_out.size()); ++j)
    q_out[j] = (j == dof && target.gripper >= 0)          ? target.gripper
               : j < static_cast<int>(last_target.size()) ? last_target[j]
                                                          : state.position[j];
  return true;
}

}  // namespace avaloha::host
