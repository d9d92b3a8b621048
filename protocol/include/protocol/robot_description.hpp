// The one description of AV-ALOHA's arms and cameras (arm <-> bus <-> servo layout <-> slice of the
// simulated world's controls <-> joint names), read by hal/, sim/, firmware-sim/ and the app layer.
#pragma once

#include <array>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace avaloha::protocol {

enum class ArmRole : unsigned char { kFollower, kActiveVision, kLeader };
// Which side of the table an arm is on (a leader and the follower it drives share a side).
enum class Side : unsigned char { kCentre, kLeft, kRight };

// The original system's gripper calibration of an arm (avaloha_facts 1.7): the gripper joint's
// position, rad, when open and when closed.
struct GripperConstants {
  double open = 0.0, close = 0.0;
};

inline constexpr int kDescribedJoints = 7;

struct ArmDescription {
  std::string_view name;    // "left": the arm's name on every backend
  std::string_view bus;     // "puppet_left": its bus (udev link /dev/ttyDXL_<bus>, firmware-sim)
  std::string_view layout;  // "vx300s": its servo layout (arm_layout.hpp)
  ArmRole role;
  Side side;
  std::string_view alias;  // another name the arm answers to ("av"); empty: none
  // The arm's first index in the simulated world's control vector (7 per arm); -1: not simulated.
  int first_control;
  // The joints in control order, as every backend names them ("waist", ..., "gripper"); the
  // qualified name "left_waist" is arm + "_" + joint.
  std::array<std::string_view, kDescribedJoints> joints;
  // The same joints in the MuJoCo model (the AV arm's wrists keep the authors' "_joint" suffix).
  std::array<std::string_view, kDescribedJoints> model_joints;
  // The original system's gripper constants; has_gripper false: no gripper (the AV arm pans).
  bool has_gripper;
  GripperConstants gripper;
  // The joint's index in `joints`, or -1.
  int joint_index(std::string_view joint) const noexcept;
};

struct CameraDescription {
  std::string_view name;   // as recorded (observations/images/<name>) and in the MuJoCo model
  std::string_view mount;  // where it is on the rig
  bool on_av_arm;          // carried by the AV arm (absent from the 2-arm scene)
  std::string_view arm;    // the arm that carries it; empty: static
  Side eye;  // the ZED Mini's left or right eye (what the headset shows); kCentre: none
  std::string_view group;  // its group in the paper's camera configurations: AV, Static, Wrist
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
// By arm name, alias or bus name; nullptr when there is none.
const ArmDescription* find_arm(std::string_view name_or_bus) noexcept;
// The arm of a role and side (the left follower, the AV arm); nullptr when there is none.
const ArmDescription* find_arm(ArmRole role, Side side = Side::kCentre) noexcept;
// The 7-DoF arm that carries the ZED Mini.
const ArmDescription& active_vision_arm() noexcept;
// The bus names, ", "-separated, for error messages and help.
std::string bus_names();
// "BUS=LAYOUT" of the first arm: an example for help texts.
std::string bus_spec_example();
// "left" + "waist" -> "left_waist": the name in episodes, trajectories and black boxes.
std::string qualified_joint(std::string_view arm, std::string_view joint);
// The names of the arms, ", "-separated, for error messages.
std::string arm_names();
// "left, right or middle": the simulated arms, for messages.
std::string simulated_arm_names();

// The six simulated cameras, in the order they are rendered and recorded.
std::span<const CameraDescription> cameras() noexcept;
// The ZED Mini's eye on a side (kLeft, kRight); nullptr for kCentre.
const CameraDescription* eye_camera(Side side) noexcept;
// The paper's seven camera configurations ("AV", "AV+Static", ...: groups joined by '+'), in
// its order, and the cameras of one (empty: not a configuration).
std::span<const std::string_view> camera_configurations() noexcept;
std::vector<std::string> cameras_of_configuration(std::string_view configuration);

}  // namespace avaloha::protocol
