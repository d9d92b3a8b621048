#include "protocol/robot_description.hpp"

namespace avaloha::protocol {

namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

namespace {
using J = std::array<std::string_view, kDescribedJoints>;
constexpr J kManipulator = {"waist",       "shoulder",     "elbow",  "forearm_roll",
                            "wrist_angle", "wrist_rotate", "gripper"};
// The AV arm is a ViperX-300s whose gripper servo pans the camera (wrist_3).
constexpr J kAvArm = {"waist",   "shoulder", "elbow",  "forearm_roll",
                      "wrist_1", "wrist_2",  "wrist_3"};

constexpr ArmDescription kArms[] = {
    {"left",
     "puppet_left",
     "vx300s",
     ArmRole::kFollower,
     0,
     kManipulator,
     {"left_waist", "left_shoulder", "left_elbow", "left_forearm_roll", "left_wrist_angle",
      "left_wrist_rotate", "left_gripper"}},
    {"right",
     "puppet_right",
     "vx300s",
     ArmRole::kFollower,
     7,
     kManipulator,
     {"right_waist", "right_shoulder", "right_elbow", "right_forearm_roll", "right_wrist_angle",
      "right_wrist_rotate", "right_gripper"}},
    {"middle",
     "puppet_middle",
     "av7",
     ArmRole::kActiveVision,
     14,
     kAvArm,
     {"middle_waist", "middle_shoulder", "middle_elbow", "middle_forearm_roll",
      "middle_wrist_1_joint", "middle_wrist_2_joint", "middle_wrist_3_joint"}},
    {"leader_left", "master_left", "wx250s", ArmRole::kLeader, -1, kManipulator, {}},
    {"leader_right", "master_right", "wx250s", ArmRole::kLeader, -1, kManipulator, {}},
};

// avaloha_facts: cam_high / cam_low are the static D405s, the wrist D405s, the ZED Mini's eyes.
constexpr CameraDescription kCameras[] = {
    {"overhead_cam", "static, above the table (cam_high, RealSense D405)", false},
    {"worms_eye_cam", "static, low in front (cam_low, RealSense D405)", false},
    {"wrist_cam_left", "left follower's wrist (RealSense D405)", false},
    {"wrist_cam_right", "right follower's wrist (RealSense D405)", false},
    {"zed_cam_left", "AV arm, ZED Mini left eye", true},
    {"zed_cam_right", "AV arm, ZED Mini right eye", true},
};
}  // namespace

JointMotionLimits motion_limits(std::string_view joint) noexcept {
  // Velocity: pi rad/s, the joints' URDF limit (vx300s_7dof.urdf: velocity 3.14159 on every
  // joint) and what the servos themselves allow (Velocity_Limit 131 x 0.229 rpm = 30 rpm on
  // every servo of the Interbotix configs). Acceleration: no specification gives one (the
  // followers run with Profile_Acceleration 0, no profile at all); 20 rad/s^2 reaches pi rad/s
  // in 0.16 s and stops from it within 0.25 rad, below what two XM540-W270s (2 x 10.6 N m at
  // 12 V) give the shoulder against gravity and the model's inertia (~28 rad/s^2), and above
  // what the scripted demonstrations need (16 rad/s^2 keeps all 100 sampled starts
  // succeeding, 8 does not: docs/RELIABILITY.md). Gripper: the servo's pi rad/s over the
  // fingers' ~1.05 rad span is 3 ranges a second.
  if (joint == "gripper") return {3.0, 30.0};
  return {kPi, 20.0};
}

std::span<const ArmDescription> arms() noexcept {
  return kArms;
}
std::span<const ArmDescription> simulated_arms() noexcept {
  return {kArms, 3};
}

const ArmDescription* find_arm(std::string_view name_or_bus) noexcept {
  for (const auto& a : kArms)
    if (a.name == name_or_bus || a.bus == name_or_bus) return &a;
  return nullptr;
}

std::string qualified_joint(std::string_view arm, std::string_view joint) {
  std::string s(arm);
  s += '_';
  s += joint;
  return s;
}

std::string arm_names() {
  std::string s;
  for (const auto& a : kArms) {
    if (!s.empty()) s += ", ";
    s += a.name;
  }
  return s;
}

std::span<const CameraDescription> cameras() noexcept {
  return kCameras;
}

}  // namespace avaloha::protocol
