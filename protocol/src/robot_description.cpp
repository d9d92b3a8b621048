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
    // Gripper constants: Soltanilara/av-aloha data_collection_scripts/constants.py.
    {"left",
     "puppet_left",
     "vx300s",
     ArmRole::kFollower,
     Side::kLeft,
     "",
     0,
     kManipulator,
     {"left_waist", "left_shoulder", "left_elbow", "left_forearm_roll", "left_wrist_angle",
      "left_wrist_rotate", "left_gripper"},
     true,
     {0.05982525274157524, -0.99055535531044006}},
    {"right",
     "puppet_right",
     "vx300s",
     ArmRole::kFollower,
     Side::kRight,
     "",
     7,
     kManipulator,
     {"right_waist", "right_shoulder", "right_elbow", "right_forearm_roll", "right_wrist_angle",
      "right_wrist_rotate", "right_gripper"},
     true,
     {0.11044661700725555, -1.0139613151550293}},
    {"middle",
     "puppet_middle",
     "av7",
     ArmRole::kActiveVision,
     Side::kCentre,
     "av",
     14,
     kAvArm,
     {"middle_waist", "middle_shoulder", "middle_elbow", "middle_forearm_roll",
      "middle_wrist_1_joint", "middle_wrist_2_joint", "middle_wrist_3_joint"},
     false,
     {}},
    {"leader_left",
     "master_left",
     "wx250s",
     ArmRole::kLeader,
     Side::kLeft,
     "",
     -1,
     kManipulator,
     {},
     true,
     {0.6596117615699768, -0.1672039031982422}},
    {"leader_right",
     "master_right",
     "wx250s",
     ArmRole::kLeader,
     Side::kRight,
     "",
     -1,
     kManipulator,
     {},
     true,
     {0.7240389585494995, -0.07976700365543365}},
};

// avaloha_facts: cam_high / cam_low are the static D405s, the wrist D405s, the ZED Mini's eyes.
constexpr CameraDescription kCameras[] = {
    {"overhead_cam", "static, above the table (cam_high, RealSense D405)", false, "", Side::kCentre,
     "Static"},
    {"worms_eye_cam", "static, low in front (cam_low, RealSense D405)", false, "", Side::kCentre,
     "Static"},
    {"wrist_cam_left", "left follower's wrist (RealSense D405)", false, "left", Side::kCentre,
     "Wrist"},
    {"wrist_cam_right", "right follower's wrist (RealSense D405)", false, "right", Side::kCentre,
     "Wrist"},
    {"zed_cam_left", "AV arm, ZED Mini left eye", true, "middle", Side::kLeft, "AV"},
    {"zed_cam_right", "AV arm, ZED Mini right eye", true, "middle", Side::kRight, "AV"},
};

// The paper's seven camera configurations (avaloha_facts), in its table's order.
constexpr std::string_view kConfigurations[] = {
    "AV", "AV+Static", "AV+Wrist", "AV+Static+Wrist", "Static", "Static+Wrist", "Wrist"};
}  // namespace

namespace {
// "a, b, c" (or "a, b or c" with last = " or "): one field of every arm.
std::string joined(std::span<const ArmDescription> all, std::string_view ArmDescription::*field,
                   std::string_view last) {
  std::string s;
  for (std::size_t i = 0; i < all.size(); ++i) {
    if (i > 0) s += i + 1 == all.size() ? last : std::string_view(", ");
    s += all[i].*field;
  }
  return s;
}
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

int ArmDescription::joint_index(std::string_view joint) const noexcept {
  for (int j = 0; j < kDescribedJoints; ++j)
    if (joints[static_cast<std::size_t>(j)] == joint) return j;
  return -1;
}

const ArmDescription* find_arm(std::string_view name_or_bus) noexcept {
  if (name_or_bus.empty()) return nullptr;
  for (const auto& a : kArms)
    if (a.name == name_or_bus || a.bus == name_or_bus || a.alias == name_or_bus) return &a;
  return nullptr;
}

const ArmDescription* find_arm(ArmRole role, Side side) noexcept {
  for (const auto& a : kArms)
    if (a.role == role && a.side == side) return &a;
  return nullptr;
}

const ArmDescription& active_vision_arm() noexcept {
  return *find_arm(ArmRole::kActiveVision);
}

std::string simulated_arm_names() {
  return joined(simulated_arms(), &ArmDescription::name, " or ");
}

std::string bus_names() {
  return joined(arms(), &ArmDescription::bus, ", ");
}

std::string bus_spec_example() {
  return std::string(kArms[0].bus) + "=" + std::string(kArms[0].layout);
}

std::string qualified_joint(std::string_view arm, std::string_view joint) {
  std::string s(arm);
  s += '_';
  s += joint;
  return s;
}

std::string arm_names() {
  return joined(arms(), &ArmDescription::name, ", ");
}

std::span<const CameraDescription> cameras() noexcept {
  return kCameras;
}

const CameraDescription* eye_camera(Side side) noexcept {
  if (side == Side::kCentre) return nullptr;
  for (const auto& c : kCameras)
    if (c.eye == side) return &c;
  return nullptr;
}

std::span<const std::string_view> camera_configurations() noexcept {
  return kConfigurations;
}

std::vector<std::string> cameras_of_configuration(std::string_view configuration) {
  bool known = false;
  for (const auto c : kConfigurations)
    known = known || c == configuration;
  if (!known) return {};
  std::vector<std::string> cams;
  std::size_t at = 0;
  while (at <= configuration.size()) {
    const auto plus = configuration.find('+', at);
    const auto group = configuration.substr(at, plus == std::string_view::npos ? plus : plus - at);
    for (const auto& c : kCameras)
      if (c.group == group) cams.emplace_back(c.name);
    if (plus == std::string_view::npos) break;
    at = plus + 1;
  }
  return cams;
}

}  // namespace avaloha::protocol
