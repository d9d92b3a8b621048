// Kinematic chains of the three AV-ALOHA arms as plain data: product-of-exponentials forward
// kinematics and geometric Jacobians of any named frame, without MuJoCo and without allocation.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

namespace avaloha::kin {

inline constexpr int kMaxDof = 7;
inline constexpr int kMaxFrames = 6;

enum class ArmId : std::uint8_t { kLeft, kRight, kMiddle };
const char* arm_name(ArmId arm) noexcept;
std::optional<ArmId> parse_arm(std::string_view name) noexcept;

// What avaloha-kin-gen writes from the simulation's model: every vector in the world frame with
// all the arm's joints at zero, so a revolute joint is its axis and a point on it.
struct JointSpec {
  const char* name;
  std::array<double, 3> axis;
  std::array<double, 3> anchor;
  double lower, upper;  // rad
};
enum class FrameKind : std::uint8_t { kSite, kCamera };
struct FrameSpec {
  const char* name;  // the MJCF site or camera name
  FrameKind kind;
  std::array<double, 3> pos;
  std::array<double, 9> rot;  // row-major; a camera looks along -z with y up (MuJoCo)
};
struct ChainSpec {
  const char* name;  // left | right | middle
  int dof;
  std::array<JointSpec, kMaxDof> joints;
  int frame_count;
  std::array<FrameSpec, kMaxFrames> frames;
  int ee_frame;  // index of the frame the IK drives (gripper_control, zed_camera_center)
  std::array<double, 3> base_pos;
  std::array<double, 9> base_rot;
};
// The chains generated at build time from sim/models (see host/CMakeLists.txt).
const ChainSpec& builtin_chain_spec(ArmId arm) noexcept;
// Where the built-in chains came from: the model files and their content hash.
std::string_view builtin_chain_origin() noexcept;

struct Pose {
  Eigen::Matrix3d rot = Eigen::Matrix3d::Identity();
  Eigen::Vector3d pos = Eigen::Vector3d::Zero();
};
Pose operator*(const Pose& a, const Pose& b) noexcept;
Pose inverse(const Pose& p) noexcept;
Eigen::Quaterniond quaternion(const Pose& p) noexcept;  // normalised, w >= 0
Pose pose_from(const Eigen::Vector3d& pos, const Eigen::Quaterniond& q) noexcept;
bool is_finite(const Pose& p) noexcept;
// Orthonormal with determinant +1, each entry of R R^T - I within `tolerance`.
bool is_rotation(const Eigen::Matrix3d& r, double tolerance = 1e-9) noexcept;
// The rotation taking `current` to `target`, as a world-frame rotation vector (axis * angle,
// angle in [0, pi]). Exact at every angle, unlike the sin-based error of the original code.
Eigen::Vector3d rotation_error(const Eigen::Matrix3d& target,
                               const Eigen::Matrix3d& current) noexcept;

// Joint vectors and Jacobians with a fixed maximum size: Eigen never allocates for them.
using JointVector = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxDof, 1>;
// Rows 0-2: velocity of the frame's origin; rows 3-5: angular velocity (both world frame).
using Jacobian = Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::ColMajor, 6, kMaxDof>;

class Chain;
// The start pose of each arm (avaloha_facts.md 1.8; the same numbers as sim::kArmHome / kAvHome,
// which test_kin checks): the IK's default start and the AV arm's posture target.
JointVector home_pose(ArmId arm);

class Chain {
 public:
  // Throws std::invalid_argument naming what is wrong (dof, a non-unit axis, limits, frames).
  explicit Chain(const ChainSpec& spec);
  static Chain builtin(ArmId arm) { return Chain(builtin_chain_spec(arm)); }

  std::string_view name() const noexcept { return name_; }
  int dof() const noexcept { return dof_; }
  std::string_view joint_name(int j) const noexcept { return joint_names_[j]; }
  const JointVector& lower() const noexcept { return lower_; }
  const JointVector& upper() const noexcept { return upper_; }
  bool within_limits(const JointVector& q, double tolerance = 0) const noexcept;

  int frame_count() const noexcept { return frame_count_; }
  int ee_frame() const noexcept { return ee_frame_; }
  int frame_index(std::string_view name) const noexcept;  // -1 when unknown
  std::string_view frame_name(int f) const noexcept { return frame_names_[f]; }
  FrameKind frame_kind(int f) const noexcept { return frame_kinds_[f]; }
  const Pose& base() const noexcept { return base_; }

  // q must hold dof() values; frame must be a valid index (checked by the callers' APIs).
  Pose fk(const JointVector& q, int frame) const noexcept;
  void fk_jacobian(const JointVector& q, int frame, Pose& pose, Jacobian& jac) const noexcept;

 private:
  // exp(S_j q_j): the rotation by q_j about joint j's axis through its anchor, (R, a - R a).
  Pose joint_motion(int j, double q) const noexcept;

  std::string_view name_;
  int dof_ = 0;
  std::array<Eigen::Vector3d, kMaxDof> axis_{}, anchor_{};
  std::array<std::string_view, kMaxDof> joint_names_{};
  JointVector lower_, upper_;
  int frame_count_ = 0, ee_frame_ = 0;
  std::array<Pose, kMaxFrames> home_{};  // frame poses at q = 0 (PoE "M")
  std::array<std::string_view, kMaxFrames> frame_names_{};
  std::array<FrameKind, kMaxFrames> frame_kinds_{};
  Pose base_;
};

}  // namespace avaloha::kin
