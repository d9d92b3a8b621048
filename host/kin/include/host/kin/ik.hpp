// Inverse kinematics for AV-ALOHA: damped-least-squares differential IK with a null-space posture
// pull (the AV arm), cost-function IK (the manipulators) and look-at targets for gaze following.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <random>

#include "host/kin/chain.hpp"

namespace avaloha::kin {

enum class IkOutcome : std::uint8_t {
  kConverged,       // within the position and orientation tolerances
  kIterationLimit,  // still closing in when the iteration budget ran out
  kStalled,   // no more progress: the target is out of reach, or limits or a singularity block it
  kRejected,  // bad input (see IkInputError): q_out holds q_start clamped to the limits, or is
              // left alone when q_start itself is unusable
};
enum class IkInputError : std::uint8_t {
  kNone,
  kWrongJointCount,
  kNonFiniteJoints,
  kNonFiniteTarget,  // or a matrix that is not a rotation
};
const char* ik_outcome_name(IkOutcome o) noexcept;
const char* ik_input_error_name(IkInputError e) noexcept;

struct IkStatus {
  IkOutcome outcome = IkOutcome::kRejected;
  IkInputError error = IkInputError::kNone;
  int iterations = 0;
  double pos_residual = 0;        // m, |p_target - p(q_out)|
  double rot_residual = 0;        // rad, angle between target and reached orientation
  int limit_hits = 0;             // joint-range clips summed over iterations
  std::uint32_t limit_mask = 0;   // bit j: joint j was clipped at least once
  bool velocity_clipped = false;  // a joint step was limited to max_joint_velocity
  bool target_clamped = false;    // the cost IK shortened the step to the target
  bool singular = false;          // smallest singular value below singular_threshold
  double min_singular_value = 0;  // of the Jacobians met; 0 when the start already met the target
  bool converged() const noexcept { return outcome == IkOutcome::kConverged; }
};

// avaloha_facts.md 5.5; defaults are the paper's simulation values for the AV arm.
struct DlsParams {
  double k_pos = 0.9, k_ori = 0.9;
  double damping = 1e-4;  // lambda in J^T (J J^T + lambda I)^-1
  std::array<double, kMaxDof> k_null = {10, 10, 10, 10, 5, 5, 5};
  std::array<double, kMaxDof> q_rest = {0, -0.8, 0.8, 0, 0.5, 0, 0};
  double max_joint_velocity = 3.14;  // rad/s
  // rad/s; caps the posture pull alone (not in the paper: see docs/KINEMATICS.md)
  double max_null_velocity = 0.5;
  double dt = 0.04;     // s, integration step of one iteration
  int iterations = 10;  // per solve (one control tick)
  double blend = 1.0;   // q_out = q_start + blend (q - q_start)
  double pos_tolerance = 1e-3, rot_tolerance = 1e-2;
  double singular_threshold = 1e-3;
  static DlsParams paper_sim() { return {}; }
  static DlsParams paper_real() {
    DlsParams p;
    p.k_pos = p.k_ori = 0.3;
    p.dt = 0.02;
    return p;
  }
};

class DlsIk {
 public:
  // frame < 0: the chain's end effector. Throws std::invalid_argument for bad parameters.
  DlsIk(const Chain& chain, const DlsParams& params = {}, int frame = -1);
  // Never throws, never allocates. max_iterations < 0: params.iterations.
  IkStatus solve(const Pose& target, const JointVector& q_start, JointVector& q_out,
                 int max_iterations = -1) const noexcept;
  const Chain& chain() const noexcept { return chain_; }
  const DlsParams& params() const noexcept { return params_; }
  int frame() const noexcept { return frame_; }

 private:
  const Chain& chain_;
  DlsParams params_;
  int frame_;
};

// avaloha_facts.md 5.6; defaults are the paper's simulation values for the manipulators.
struct GradParams {
  double step = 1e-4;  // finite-difference h
  double min_cost_delta = 1e-12;
  int max_iterations = 50;
  double position_weight = 500, rotation_weight = 100;
  std::array<double, kMaxDof> joint_center_weight = {10, 10, 1, 50, 1, 1, 1};
  std::array<double, kMaxDof> joint_displacement_weight = {50, 50, 50, 50, 50, 50, 50};
  double pos_tolerance = 1e-3, rot_tolerance = 1e-3;
  double max_pos_diff = 0.1, max_rot_diff = 0.3;  // per solve; <= 0 disables the clamp
  double blend = 0.9;                             // joint_p
  // After the paper's descent, descend on the pose alone (docs/KINEMATICS.md); false is the paper.
  bool polish = true;
  static GradParams paper() {
    GradParams p;
    p.polish = false;
    return p;
  }
};

class GradIk {
 public:
  GradIk(const Chain& chain, const GradParams& params = {}, int frame = -1);
  IkStatus solve(const Pose& target, const JointVector& q_start, JointVector& q_out) const noexcept;
  // The cost the solver descends and its gradient (exposed for tests and tools).
  double cost(const Pose& target, const JointVector& q, const JointVector& q_start) const noexcept;
  void cost_gradient(const Pose& target, const JointVector& q, const JointVector& q_start,
                     JointVector& g) const noexcept {
    Pose at_q;
    gradient(target, q, q_start, 1.0, g, at_q);
  }
  const Chain& chain() const noexcept { return chain_; }
  const GradParams& params() const noexcept { return params_; }

 private:
  double cost_scaled(const Pose& target, const JointVector& q, const JointVector& q_start,
                     double regulariser) const noexcept;
  // Also returns the pose at q it computed on the way.
  void gradient(const Pose& target, const JointVector& q, const JointVector& q_start,
                double regulariser, JointVector& g, Pose& at_q) const noexcept;
  bool descend(const Pose& goal, const JointVector& q0, double regulariser, JointVector& q,
               IkStatus& st) const noexcept;

  const Chain& chain_;
  GradParams params_;
  int frame_;
  JointVector centre_, centre_weight_;
};

// Repeats per-tick solves (each from the previous answer) until converged or `ticks` run out:
// what a target held for that many ticks reaches. For tools and tests.
template <class Solver>
IkStatus solve_ticks(const Solver& ik, const Pose& target, const JointVector& q_start,
                     JointVector& q_out, int ticks) noexcept {
  JointVector q = q_start;
  IkStatus total;
  double last = 0;
  int flat = 0;
  for (int t = 0; t < ticks; ++t) {
    const IkStatus s = ik.solve(target, q, q_out);
    const IkStatus before = total;
    total = s;
    total.iterations += before.iterations;
    total.limit_hits += before.limit_hits;
    total.limit_mask |= before.limit_mask;
    total.velocity_clipped = total.velocity_clipped || before.velocity_clipped;
    total.target_clamped = total.target_clamped || before.target_clamped;
    if (s.outcome == IkOutcome::kConverged || s.outcome == IkOutcome::kRejected) return total;
    // Three ticks without progress: out of reach (or held by limits); stop and say so.
    const double residual = s.pos_residual + 0.1 * s.rot_residual;
    flat = (t > 0 && last - residual < 1e-7 + 1e-6 * last) ? flat + 1 : 0;
    last = residual;
    if (flat >= 3) {
      total.outcome = IkOutcome::kStalled;
      return total;
    }
    q = q_out;
  }
  total.outcome = IkOutcome::kIterationLimit;
  return total;
}

// A target anywhere in the workspace: solve_ticks from q_start, then from up to `restarts` seeds
// drawn uniformly in the joint range from `rng` (seeded by the caller, so the answer is
// reproducible); the first converged answer wins, else the closest one.
template <class Solver>
IkStatus solve_restarts(const Solver& ik, const Pose& target, const JointVector& q_start,
                        JointVector& q_out, int ticks, int restarts,
                        std::mt19937_64& rng) noexcept {
  const Chain& chain = ik.chain();
  IkStatus best = solve_ticks(ik, target, q_start, q_out, ticks);
  if (best.outcome == IkOutcome::kRejected || best.converged()) return best;
  JointVector seed(chain.dof()), out(chain.dof()), best_q = q_out;
  int iterations = best.iterations;
  for (int r = 0; r < restarts; ++r) {
    for (int j = 0; j < chain.dof(); ++j) {
      std::uniform_real_distribution<double> u(chain.lower()[j], chain.upper()[j]);
      seed[j] = u(rng);
    }
    const IkStatus s = solve_ticks(ik, target, seed, out, ticks);
    iterations += s.iterations;
    if (s.converged() ||
        s.pos_residual + 0.1 * s.rot_residual < best.pos_residual + 0.1 * best.rot_residual) {
      best = s;
      best_q = out;
      if (s.converged()) break;
    }
  }
  best.iterations = iterations;
  q_out = best_q;
  return best;
}

// Gaze following: the camera pose that watches `point` from `distance` metres, on the line from
// the camera's current position to the point, level (no roll), with the site's axes (x toward
// the point, y left, z up). Empty for non-finite input or a distance <= 0.
std::optional<Pose> look_at(const Pose& camera_now, const Eigen::Vector3d& point,
                            double distance) noexcept;

}  // namespace avaloha::kin
