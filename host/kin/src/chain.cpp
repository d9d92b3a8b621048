// Product-of-exponentials kinematics over revolute joints given in the world frame at q = 0.
#include "host/kin/chain.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "protocol/robot_description.hpp"

namespace avaloha::kin {

// ArmId is the arm's index among the robot description's simulated arms.
const char* arm_name(ArmId arm) noexcept {
  const auto arms = protocol::simulated_arms();
  const auto i = static_cast<std::size_t>(arm);
  return i < arms.size() ? arms[i].name.data() : "?";  // the description's names are literals
}

std::optional<ArmId> parse_arm(std::string_view name) noexcept {
  const auto* d = protocol::find_arm(name);
  if (d == nullptr || d->first_control < 0) return std::nullopt;
  return static_cast<ArmId>(d - protocol::simulated_arms().data());
}

Pose operator*(const Pose& a, const Pose& b) noexcept {
  Pose out;
  out.rot.noalias() = a.rot * b.rot;
  out.pos.noalias() = a.rot * b.pos;
  out.pos += a.pos;
  return out;
}

Pose inverse(const Pose& p) noexcept {
  Pose out;
  out.rot = p.rot.transpose();
  out.pos.noalias() = -(out.rot * p.pos);
  return out;
}

Eigen::Quaterniond quaternion(const Pose& p) noexcept {
  Eigen::Quaterniond q(p.rot);
  q.normalize();
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  return q;
}

Pose pose_from(const Eigen::Vector3d& pos, const Eigen::Quaterniond& q) noexcept {
  Pose out;
  out.rot = q.normalized().toRotationMatrix();
  out.pos = pos;
  return out;
}

bool is_finite(const Pose& p) noexcept {
  return p.rot.allFinite() && p.pos.allFinite();
}

bool is_rotation(const Eigen::Matrix3d& r, double tolerance) noexcept {
  return (r * r.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < tolerance &&
         r.determinant() > 0;
}

Eigen::Vector3d rotation_error(const Eigen::Matrix3d& target,
                               const Eigen::Matrix3d& current) noexcept {
  const Eigen::Matrix3d delta = target * current.transpose();
  // Through the quaternion: well conditioned at every angle, including pi.
  Eigen::Quaterniond q(delta);
  q.normalize();
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  const double s = q.vec().norm();
  if (s < 1e-12) return 2.0 * q.vec();  // small angle: angle * axis ~= 2 * vec
  const double angle = 2.0 * std::atan2(s, q.w());
  return q.vec() * (angle / s);
}

JointVector home_pose(ArmId arm) {
  JointVector q(arm == ArmId::kMiddle ? 7 : 6);
  if (arm == ArmId::kMiddle)
    q << 0, -0.8, 0.8, 0, 0.5, 0, 0;
  else
    q << 0, -0.082, 1.06, 0, -0.953, 0;
  return q;
}

namespace {

Eigen::Vector3d vec3(const std::array<double, 3>& a) {
  return {a[0], a[1], a[2]};
}

Eigen::Matrix3d mat3(const std::array<double, 9>& r) {
  Eigen::Matrix3d m;
  m << r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8];
  return m;
}

[[noreturn]] void bad(const ChainSpec& spec, const std::string& what) {
  throw std::invalid_argument(std::string("kinematic chain '") + (spec.name ? spec.name : "?") +
                              "': " + what + " (regenerate it with avaloha-kin-gen)");
}

}  // namespace

Chain::Chain(const ChainSpec& spec) {
  if (spec.name == nullptr) bad(spec, "no name");
  name_ = spec.name;
  if (spec.dof < 1 || spec.dof > kMaxDof)
    bad(spec, "dof " + std::to_string(spec.dof) + " not in 1..7");
  dof_ = spec.dof;
  lower_.resize(dof_);
  upper_.resize(dof_);
  for (int j = 0; j < dof_; ++j) {
    const JointSpec& js = spec.joints[j];
    if (js.name == nullptr) bad(spec, "joint " + std::to_string(j) + " has no name");
    axis_[j] = vec3(js.axis);
    anchor_[j] = vec3(js.anchor);
    if (!axis_[j].allFinite() || std::abs(axis_[j].norm() - 1) > 1e-9)
      bad(spec, std::string("joint ") + js.name + " axis is not a unit vector");
    if (!anchor_[j].allFinite()) bad(spec, std::string("joint ") + js.name + " anchor not finite");
    if (!(js.lower < js.upper)) bad(spec, std::string("joint ") + js.name + " has lower >= upper");
    joint_names_[j] = js.name;
    lower_[j] = js.lower;
    upper_[j] = js.upper;
  }
  if (spec.frame_count < 1 || spec.frame_count > kMaxFrames)
    bad(spec, "frame count " + std::to_string(spec.frame_count) + " not in 1..6");
  frame_count_ = spec.frame_count;
  for (int f = 0; f < frame_count_; ++f) {
    const FrameSpec& fs = spec.frames[f];
    if (fs.name == nullptr) bad(spec, "frame " + std::to_string(f) + " has no name");
    home_[f].pos = vec3(fs.pos);
    home_[f].rot = mat3(fs.rot);
    if (!is_finite(home_[f]) || !is_rotation(home_[f].rot))
      bad(spec, std::string("frame ") + fs.name + " has no valid pose");
    frame_names_[f] = fs.name;
    frame_kinds_[f] = fs.kind;
  }
  if (spec.ee_frame < 0 || spec.ee_frame >= frame_count_)
    bad(spec, "end-effector frame out of range");
  ee_frame_ = spec.ee_frame;
  base_.pos = vec3(spec.base_pos);
  base_.rot = mat3(spec.base_rot);
  if (!is_finite(base_) || !is_rotation(base_.rot)) bad(spec, "base pose is not a valid pose");
}

bool Chain::within_limits(const JointVector& q, double tolerance) const noexcept {
  if (q.size() != dof_) return false;
  for (int j = 0; j < dof_; ++j)
    if (!(q[j] >= lower_[j] - tolerance && q[j] <= upper_[j] + tolerance)) return false;
  return true;
}

int Chain::frame_index(std::string_view name) const noexcept {
  for (int f = 0; f < frame_count_; ++f) {
    const std::string_view full = frame_names_[f];
    // "left_gripper" answers to "gripper" too: the arm prefix is optional.
    if (full == name) return f;
    if (full.size() == name_.size() + 1 + name.size() && full.starts_with(name_) &&
        full[name_.size()] == '_' && full.ends_with(name))
      return f;
  }
  return -1;
}

Pose Chain::joint_motion(int j, double q) const noexcept {
  Pose step;
  step.rot = Eigen::AngleAxisd(q, axis_[j]).toRotationMatrix();
  step.pos.noalias() = anchor_[j] - step.rot * anchor_[j];
  return step;
}

Pose Chain::fk(const JointVector& q, int frame) const noexcept {
  Pose t;
  for (int j = 0; j < dof_; ++j)
    t = t * joint_motion(j, q[j]);
  return t * home_[frame];
}

void Chain::fk_jacobian(const JointVector& q, int frame, Pose& pose, Jacobian& jac) const noexcept {
  std::array<Eigen::Vector3d, kMaxDof> w, a;
  Pose t;
  for (int j = 0; j < dof_; ++j) {
    // The joint's current world axis and anchor: moved by the joints before it.
    w[j].noalias() = t.rot * axis_[j];
    a[j].noalias() = t.rot * anchor_[j];
    a[j] += t.pos;
    t = t * joint_motion(j, q[j]);
  }
  pose = t * home_[frame];
  jac.resize(6, dof_);
  for (int j = 0; j < dof_; ++j) {
    jac.block<3, 1>(0, j) = w[j].cross(pose.pos - a[j]);
    jac.block<3, 1>(3, j) = w[j];
  }
}

}  // namespace avaloha::kin
