// The one description of AV-ALOHA's arms and cameras (arm <-> bus <-> servo layout <-> slice of the
// simulated world's controls <-> joint names), read by hal/, sim/, firmware-sim/ and the app layer.
#pragma once

#include <array>
#include <span>
#include <string>
#include <string_view>

namespace avaloha::protocol {

enum class ArmRole : unsigned char { kFollower, kActiveVision, kLeader };

inline constexpr int kDescribedJoints = 7;

struct ArmDescription {
  std::string_view name;    // "left": the arm's name on every backend
  std::string_view bus;     // "puppet_left": its bus (udev link /dev/ttyDXL_<bus>, firmware-sim)
  std::string_view layout;  // "vx300s": its servo layout (arm_layout.hpp)
  ArmRole role;
  // The arm's first index in the simulated world's control vector (7 per arm); -1: not simulated.
  int first_control;
  // The joints in control order, as every backend names them ("waist", ..., "gripper"); the
  // qualified name "left_waist" is arm + "_" + joint.
  std::array<std::string_view, kDescribedJoints> joints;
  // The same joints in the MuJoCo model (the AV arm's wrists keep the authors' "_joint" suffix).
  std::array<std::string_view, kDescribedJoints> model_joints;
};

struct CameraDescription {
  std::string_view name;   // as recorded (observations/images/<name>) and in the MuJoCo model
  std::string_view mount;  // where it is on the rig
  bool on_av_arm;          // carried by the AV arm (absent from the 2-arm scene)
};

// How fast the safety envelope lets a joint be commanded to move (docs/RELIABILITY.md has the
// sources): rad/s and rad/s^2 for a revolute joint; for a gripper, per second of its normalised
// 0 (closed) .. 1 (open) range.
struct JointMotionLimits {
  double velocity;
  double acceleration;
};
// By joint name as the arms name them ("waist", "gripper"); the same on every arm.
JointMotionLimits motion_limits(std::string_view joint) noexcept;

// The five arms: left, right (ViperX-300s followers), middle (the 7-DoF AV arm), leader_left,
// leader_right (WidowX-250 leaders).
std::span<const ArmDescription> arms() noexcept;
// The three arms the simulation, the scripted demonstrations and the policies command.
std::span<const ArmDescription> simulated_arms() noexcept;
// By arm name ("left") or bus name ("puppet_left"); nullptr when there is none.
const ArmDescription* find_arm(std::string_view name_or_bus) noexcept;
// "left" + "waist" -> "left_waist": the name in episodes, trajectories and black boxes.
std::string qualified_joint(std::string_view arm, std::string_view joint);
// The names of the arms, ", "-separated, for error messages.
std::string arm_names();

// The six simulated cameras, in the order they are rendered and recorded.
std::span<const CameraDescription> cameras() noexcept;

}  // namespace avaloha::protocol
