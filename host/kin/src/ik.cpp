// Damped-least-squares IK, cost-function IK and look-at targets (avaloha_facts.md 5.4-5.6).
#include "host/kin/ik.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <stdexcept>

namespace avaloha::kin {

const char* ik_outcome_name(IkOutcome o) noexcept {
  switch (o) {
    case IkOutcome::kConverged:
      return "converged";
    case IkOutcome::kIterationLimit:
      return "iteration limit";
    case IkOutcome::kStalled:
      return "stalled (out of reach, or held by limits or a singularity)";
    case IkOutcome::kRejected:
      return "rejected";
  }
  return "?";
}

const char* ik_input_error_name(IkInputError e) noexcept {
  switch (e) {
    case IkInputError::kNone:
      return "none";
    case IkInputError::kWrongJointCount:
      return "joint vector has the wrong number of values";
    case IkInputError::kNonFiniteJoints:
      return "joint vector holds NaN or infinity";
    case IkInputError::kNonFiniteTarget:
      return "target pose holds NaN or infinity";
  }
  return "?";
}

namespace {

int resolve_frame(const Chain& chain, int frame) {
  if (frame < 0) return chain.ee_frame();
  if (frame >= chain.frame_count())
    throw std::invalid_argument("IK frame " + std::to_string(frame) + " is not a frame of chain " +
                                std::string(chain.name()));
  return frame;
}

// Checks the inputs every solver shares; on success q holds q_start clamped to the limits.
IkStatus check_inputs(const Chain& chain, const Pose& target, const JointVector& q_start,
                      JointVector& q_out, JointVector& q) noexcept {
  IkStatus st;
  st.outcome = IkOutcome::kRejected;
  if (q_start.size() != chain.dof()) {
    st.error = IkInputError::kWrongJointCount;
    return st;
  }
  if (!q_start.allFinite()) {
    st.error = IkInputError::kNonFiniteJoints;
    return st;
  }
  q = q_start.cwiseMax(chain.lower()).cwiseMin(chain.upper());
  if (!is_finite(target) || !is_rotation(target.rot, 1e-6)) {
    q_out = q;
    st.error = IkInputError::kNonFiniteTarget;
    return st;
  }
  st.outcome = IkOutcome::kIterationLimit;
  return st;
}

// Clips q into the joint range and books each clip.
void clip_to_limits(const Chain& chain, JointVector& q, IkStatus& st) noexcept {
  for (int j = 0; j < chain.dof(); ++j) {
    if (q[j] < chain.lower()[j] || q[j] > chain.upper()[j]) {
      q[j] = std::clamp(q[j], chain.lower()[j], chain.upper()[j]);
      ++st.limit_hits;
      st.limit_mask |= 1u << j;
    }
  }
}

void set_residuals(const Pose& target, const Pose& reached, IkStatus& st) noexcept {
  st.pos_residual = (target.pos - reached.pos).norm();
  st.rot_residual = rotation_error(target.rot, reached.rot).norm();
}

}  // namespace

DlsIk::DlsIk(const Chain& chain, const DlsParams& params, int frame)
    : chain_(chain), params_(params), frame_(resolve_frame(chain, frame)) {
  if (!(params.dt > 0) || !(params.damping >= 0) || !(params.max_joint_velocity > 0) ||
      params.iterations < 1 || !(params.blend > 0 && params.blend <= 1))
    throw std::invalid_argument(
        "DLS IK parameters: need dt > 0, damping >= 0, max_joint_velocity > 0, iterations >= 1, "
        "0 < blend <= 1");
}

IkStatus DlsIk::solve(const Pose& target, const JointVector& q_start, JointVector& q_out,
                      int max_iterations) const noexcept {
  JointVector q;
  IkStatus st = check_inputs(chain_, target, q_start, q_out, q);
  if (st.outcome == IkOutcome::kRejected) return st;
  const int n = chain_.dof();
  const int budget = max_iterations < 0 ? params_.iterations : max_iterations;
  const JointVector q0 = q;
  Pose pose;
  Jacobian jac;
  Eigen::Matrix<double, 6, 1> twist;
  JointVector dq(n), pull(n);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig;
  double previous = std::numeric_limits<double>::infinity(), residual = previous;
  st.min_singular_value = std::numeric_limits<double>::infinity();
  for (int it = 0; it < budget; ++it) {
    chain_.fk_jacobian(q, frame_, pose, jac);
    const Eigen::Vector3d ep = target.pos - pose.pos;
    const Eigen::Vector3d eo = rotation_error(target.rot, pose.rot);
    previous = residual;
    residual = ep.norm() + 0.1 * eo.norm();
    // Far inside the tolerance there is nothing left to do this tick.
    if (ep.norm() < 1e-3 * params_.pos_tolerance && eo.norm() < 1e-3 * params_.rot_tolerance) break;
    twist.head<3>() = params_.k_pos / params_.dt * ep;
    twist.tail<3>() = params_.k_ori / params_.dt * eo;
    for (int j = 0; j < n; ++j)
      pull[j] = params_.k_null[j] * (params_.q_rest[j] - q[j]);
    // Joints at a limit that the step would push further out are taken out of the Jacobian and
    // the step is solved again, so the others do the work instead of the clip undoing it.
    std::uint32_t locked = 0;
    for (int pass = 0; pass <= n; ++pass) {
      Jacobian active = jac;
      for (int j = 0; j < n; ++j)
        if (locked & (1u << j)) active.col(j).setZero();
      // J J^T = U diag(sigma^2) U^T: a 6x6 symmetric eigenproblem, cheaper than the SVD of J.
      const Eigen::Matrix<double, 6, 6> jjt = active * active.transpose();
      eig.compute(jjt);
      const Eigen::Matrix<double, 6, 1> s2 = eig.eigenvalues().cwiseMax(0.0);
      const Eigen::Matrix<double, 6, 6>& u = eig.eigenvectors();
      if (pass == 0)
        st.min_singular_value = std::min(st.min_singular_value, std::sqrt(s2.minCoeff()));
      // Damped least squares: J^T U (Sigma^2 + lambda)^-1 U^T twist, bounded as sigma -> 0.
      const Eigen::Matrix<double, 6, 1> ut = u.transpose() * twist;
      dq.noalias() =
          active.transpose() *
          (u * ut.cwiseQuotient(s2 + Eigen::Matrix<double, 6, 1>::Constant(params_.damping)));
      // Posture pull on the exact null space of the active joints: minus J^+ J pull, with the
      // directions of sigma ~ 0 counted as null.
      JointVector null_pull = pull;
      for (int j = 0; j < n; ++j)
        if (locked & (1u << j)) null_pull[j] = 0;
      Eigen::Matrix<double, 6, 1> row = u.transpose() * (active * null_pull);
      for (int i = 0; i < 6; ++i)
        row[i] = s2[i] > 1e-12 ? row[i] / s2[i] : 0.0;
      null_pull.noalias() -= active.transpose() * (u * row);
      // Large self-motion steps move the camera at second order (the paper's gains give 0.4 rad
      // per iteration far from rest), which the task term must then undo: cap them.
      const double null_fastest = null_pull.cwiseAbs().maxCoeff();
      if (null_fastest > params_.max_null_velocity)
        null_pull *= params_.max_null_velocity / null_fastest;
      dq += null_pull;
      std::uint32_t more = 0;
      for (int j = 0; j < n; ++j) {
        if (locked & (1u << j)) continue;
        const double next = q[j] + dq[j] * params_.dt;
        if (next > chain_.upper()[j] || next < chain_.lower()[j]) {
          const bool at_upper = q[j] >= chain_.upper()[j] - 1e-12 && dq[j] > 0;
          const bool at_lower = q[j] <= chain_.lower()[j] + 1e-12 && dq[j] < 0;
          if (at_upper || at_lower) more |= 1u << j;
        }
      }
      if (more == 0) break;
      locked |= more;
      st.limit_mask |= more;
    }
    // Scaled as a whole, not clipped per joint: the step keeps its direction (the original clips
    // each joint, which turns the step and makes it circle near singular poses).
    const double fastest = dq.cwiseAbs().maxCoeff();
    if (fastest > params_.max_joint_velocity) {
      dq *= params_.max_joint_velocity / fastest;
      st.velocity_clipped = true;
    }
    q += dq * params_.dt;
    clip_to_limits(chain_, q, st);
    st.iterations = it + 1;
  }
  if (params_.blend < 1) {
    q = q0 + params_.blend * (q - q0);
    clip_to_limits(chain_, q, st);
  }
  q_out = q;
  set_residuals(target, chain_.fk(q_out, frame_), st);
  st.singular = st.min_singular_value < params_.singular_threshold;
  if (!std::isfinite(st.min_singular_value)) st.min_singular_value = 0;
  if (st.pos_residual <= params_.pos_tolerance && st.rot_residual <= params_.rot_tolerance) {
    st.outcome = IkOutcome::kConverged;
  } else {
    const double now = st.pos_residual + 0.1 * st.rot_residual;
    const double before = std::min(previous, residual);
    st.outcome = (std::isfinite(before) && before - now < 1e-9 + 1e-6 * before)
                     ? IkOutcome::kStalled
                     : IkOutcome::kIterationLimit;
  }
  return st;
}

GradIk::GradIk(const Chain& chain, const GradParams& params, int frame)
    : chain_(chain), params_(params), frame_(resolve_frame(chain, frame)) {
  if (!(params.step > 0) || params.max_iterations < 1 || !(params.blend > 0 && params.blend <= 1))
    throw std::invalid_argument(
        "cost IK parameters: need step > 0, max_iterations >= 1, 0 < blend <= 1");
  const int n = chain.dof();
  centre_.resize(n);
  centre_weight_.resize(n);
  for (int j = 0; j < n; ++j) {
    centre_[j] = 0.5 * (chain.lower()[j] + chain.upper()[j]);
    centre_weight_[j] =
        params.joint_center_weight[j] / (0.5 * (chain.upper()[j] - chain.lower()[j]));
  }
}

double GradIk::cost(const Pose& target, const JointVector& q,
                    const JointVector& q_start) const noexcept {
  return cost_scaled(target, q, q_start, 1.0);
}

double GradIk::cost_scaled(const Pose& target, const JointVector& q, const JointVector& q_start,
                           double regulariser) const noexcept {
  const Pose p = chain_.fk(q, frame_);
  const double ep = params_.position_weight * (target.pos - p.pos).norm();
  const double eo = params_.rotation_weight * rotation_error(target.rot, p.rot).norm();
  double c = ep * ep + eo * eo;
  if (regulariser == 0) return c;
  for (int j = 0; j < chain_.dof(); ++j) {
    const double a = centre_weight_[j] * (q[j] - centre_[j]);
    const double b = params_.joint_displacement_weight[j] * (q[j] - q_start[j]);
    c += regulariser * (a * a + b * b);
  }
  return c;
}

void GradIk::gradient(const Pose& target, const JointVector& q, const JointVector& q_start,
                      double regulariser, JointVector& g, Pose& p) const noexcept {
  Jacobian jac;
  chain_.fk_jacobian(q, frame_, p, jac);
  const double wp = params_.position_weight, wr = params_.rotation_weight;
  const Eigen::Vector3d ep = target.pos - p.pos;
  const Eigen::Vector3d eo = rotation_error(target.rot, p.rot);
  // d|ep|^2 = -2 ep . Jp dq exactly; d|eo|^2 = -2 eo . Jw dq exactly (the rotation axis is a fixed
  // direction of the log map's Jacobian).
  g.noalias() = -2 * wp * wp * (jac.topRows<3>().transpose() * ep);
  g.noalias() -= 2 * wr * wr * (jac.bottomRows<3>().transpose() * eo);
  if (regulariser == 0) return;
  for (int j = 0; j < chain_.dof(); ++j) {
    const double c = centre_weight_[j], d = params_.joint_displacement_weight[j];
    g[j] += regulariser * 2 * (c * c * (q[j] - centre_[j]) + d * d * (q[j] - q_start[j]));
  }
}

// One descent of the paper's kind (avaloha_facts.md 5.6 step 2) from q; returns the best q seen.
bool GradIk::descend(const Pose& goal, const JointVector& q0, double regulariser, JointVector& q,
                     IkStatus& st) const noexcept {
  const int n = chain_.dof();
  const double h = params_.step;
  JointVector best = q, g(n), probe(n);
  Pose at_q;
  double best_cost = cost_scaled(goal, q, q0, regulariser), previous = best_cost;
  bool flat = false;
  for (int it = 0; it < params_.max_iterations; ++it) {
    // The gradient's FK also answers whether q already meets the goal.
    gradient(goal, q, q0, regulariser, g, at_q);
    if ((goal.pos - at_q.pos).norm() < params_.pos_tolerance &&
        rotation_error(goal.rot, at_q.rot).norm() < params_.rot_tolerance)
      break;
    ++st.iterations;
    // The paper's g_j = C(q + h e_j) - C(q - h e_j) is 2 h dC/dq_j (to O(h^3)); the gradient
    // comes from one Jacobian instead of 2n FK evaluations.
    g *= 2 * h;
    const double l1 = g.cwiseAbs().sum();
    g *= h / (l1 + h);
    probe = q - g;
    const double p1 = cost_scaled(goal, probe, q0, regulariser);
    probe = q + g;
    const double p3 = cost_scaled(goal, probe, q0, regulariser);
    // A secant step to where the cost would reach zero along g.
    const double slope = 0.5 * (p3 - p1);
    double factor = 0.5 * (p1 + p3) / slope;
    if (!std::isfinite(factor) || slope == 0) factor = 0;
    q -= factor * g;
    clip_to_limits(chain_, q, st);
    const double c = cost_scaled(goal, q, q0, regulariser);
    if (c < best_cost) {
      best_cost = c;
      best = q;
    }
    if (std::abs(c - previous) <= params_.min_cost_delta) {
      flat = true;
      break;
    }
    previous = c;
  }
  q = best;
  return flat;
}

IkStatus GradIk::solve(const Pose& target, const JointVector& q_start,
                       JointVector& q_out) const noexcept {
  JointVector q;
  IkStatus st = check_inputs(chain_, target, q_start, q_out, q);
  if (st.outcome == IkOutcome::kRejected) return st;
  const JointVector q0 = q;

  // Move at most max_pos_diff / max_rot_diff towards the target in one solve.
  Pose goal = target;
  const Pose now = chain_.fk(q0, frame_);
  const Eigen::Vector3d dp = target.pos - now.pos;
  if (params_.max_pos_diff > 0 && dp.norm() > params_.max_pos_diff) {
    goal.pos = now.pos + dp * (params_.max_pos_diff / dp.norm());
    st.target_clamped = true;
  }
  const Eigen::Vector3d dr = rotation_error(target.rot, now.rot);
  if (params_.max_rot_diff > 0 && dr.norm() > params_.max_rot_diff) {
    goal.rot =
        Eigen::AngleAxisd(params_.max_rot_diff, dr.normalized()).toRotationMatrix() * now.rot;
    st.target_clamped = true;
  }

  bool flat = descend(goal, q0, 1.0, q, st);
  if (params_.polish) {
    // A 6-joint arm has no self-motion for the posture terms to use, so at their minimum they
    // pull the gripper off the target (by mm and 0.03 rad with the paper's weights). The first
    // descent picks the posture; this one, on the pose alone, lands it.
    const Pose p = chain_.fk(q, frame_);
    if ((goal.pos - p.pos).norm() >= params_.pos_tolerance ||
        rotation_error(goal.rot, p.rot).norm() >= params_.rot_tolerance)
      flat = descend(goal, q0, 0.0, q, st);
  }
  q_out = q0 + params_.blend * (q - q0);
  set_residuals(target, chain_.fk(q_out, frame_), st);
  if (st.pos_residual <= params_.pos_tolerance && st.rot_residual <= params_.rot_tolerance)
    st.outcome = IkOutcome::kConverged;
  else
    st.outcome = flat ? IkOutcome::kStalled : IkOutcome::kIterationLimit;
  return st;
}

std::optional<Pose> look_at(const Pose& camera_now, const Eigen::Vector3d& point,
                            double distance) noexcept {
  if (!is_finite(camera_now) || !point.allFinite() || !std::isfinite(distance) || !(distance > 0))
    return std::nullopt;
  Eigen::Vector3d x = point - camera_now.pos;
  x = x.norm() > 1e-9 ? Eigen::Vector3d(x.normalized()) : Eigen::Vector3d(camera_now.rot.col(0));
  Eigen::Vector3d y = Eigen::Vector3d::UnitZ().cross(x);
  if (y.norm() < 1e-6) {
    // Looking straight up or down: keep the camera's own left as left.
    y = camera_now.rot.col(1) - x * x.dot(camera_now.rot.col(1));
    if (y.norm() < 1e-6) y = x.unitOrthogonal();
  }
  y.normalize();
  Pose out;
  out.rot.col(0) = x;
  out.rot.col(1) = y;
  out.rot.col(2) = x.cross(y);
  out.pos = point - distance * x;
  return out;
}

}  // namespace avaloha::kin
