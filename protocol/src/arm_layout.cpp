#include "protocol/arm_layout.hpp"

#include <array>

namespace avaloha::protocol {
namespace {

constexpr std::uint16_t kXm540 = 1120;
constexpr std::uint16_t kXm430 = 1020;
constexpr std::uint16_t kXl430 = 1060;

// Interbotix vx300s.yaml: the reverse bit sits on the masters (2, 4) and wrist_angle (7).
constexpr std::array<ServoSlot, 9> kVx300s = {{
    {1, "waist", kXm540, 0, 255, 0, 4095, true},
    {2, "shoulder", kXm540, 1, 255, 841, 2867, true},
    {3, "shoulder_shadow", kXm540, 0, 2, 841, 2867, false},
    {4, "elbow", kXm540, 1, 255, 898, 3094, true},
    {5, "elbow_shadow", kXm540, 0, 4, 898, 3094, false},
    {6, "forearm_roll", kXm540, 0, 255, 0, 4095, true},
    {7, "wrist_angle", kXm540, 1, 255, 830, 3504, true},
    {8, "wrist_rotate", kXm430, 0, 255, 0, 4095, true},
    {9, "gripper", kXm430, 0, 255, 0, 4095, true},
}};

// wx250s.yaml: here the reverse bit sits on the shadows (3, 5).
constexpr std::array<ServoSlot, 9> kWx250s = {{
    {1, "waist", kXm430, 0, 255, 0, 4095, true},
    {2, "shoulder", kXm430, 0, 255, 819, 3345, true},
    {3, "shoulder_shadow", kXm430, 1, 2, 819, 3345, false},
    {4, "elbow", kXm430, 0, 255, 648, 3094, true},
    {5, "elbow_shadow", kXm430, 1, 4, 648, 3094, false},
    {6, "forearm_roll", kXm430, 0, 255, 0, 4095, true},
    {7, "wrist_angle", kXm430, 1, 255, 910, 3447, true},
    {8, "wrist_rotate", kXl430, 0, 255, 0, 4095, true},
    {9, "gripper", kXl430, 0, 255, 0, 4095, true},
}};

// vx300s_7dof.yaml: the ViperX-300s servos; the wrist joints are renamed and the former
// gripper servo (ID 9) is the camera pan joint wrist_3.
constexpr std::array<ServoSlot, 9> make_av7() {
  auto a = kVx300s;
  a[6].joint = "wrist_1";
  a[7].joint = "wrist_2";
  a[8].joint = "wrist_3";
  return a;
}
constexpr auto kAv7 = make_av7();

// Three 7-joint followers on one bus (IDs 1-21, no shadows): the "21 servos" case of the
// timing tables, for benchmarks and load tests; the real robot has one bus per arm.
constexpr ServoSlot slot3(std::uint8_t arm, std::uint8_t j) {
  constexpr std::string_view names[7] = {"waist",       "shoulder",     "elbow",  "forearm_roll",
                                         "wrist_angle", "wrist_rotate", "gripper"};
  return {static_cast<std::uint8_t>(arm * 7 + j + 1),
          names[j],
          j < 5 ? kXm540 : kXm430,
          0,
          255,
          0,
          4095,
          true};
}
constexpr std::array<ServoSlot, 21> make_three() {
  std::array<ServoSlot, 21> a{};
  for (std::uint8_t arm = 0; arm < 3; ++arm) {
    for (std::uint8_t j = 0; j < 7; ++j)
      a[arm * 7 + j] = slot3(arm, j);
  }
  return a;
}
constexpr auto kThree = make_three();

constexpr std::array<ArmLayout, 4> kLayouts = {{
    {"vx300s", "ViperX-300s follower arm (9 servos, shadows on shoulder and elbow)", kVx300s, 3, 0,
     131},
    {"wx250s", "WidowX-250 leader arm (9 servos, shadows on shoulder and elbow)", kWx250s, 3, 0,
     131},
    {"av7", "7-DoF AV arm: ViperX-300s with the gripper servo as camera pan (wrist_3)", kAv7, 3, 0,
     131},
    {"three_arms", "three 7-servo followers on one bus, IDs 1-21 (benchmark layout)", kThree, 3, 0,
     131},
}};

}  // namespace

std::span<const ArmLayout> all_layouts() noexcept {
  return kLayouts;
}

const ArmLayout* find_layout(std::string_view name) noexcept {
  for (const auto& l : kLayouts) {
    if (l.name == name) return &l;
  }
  return nullptr;
}

const ServoSlot* find_slot(const ArmLayout& layout, std::uint8_t id) noexcept {
  for (const auto& s : layout.servos) {
    if (s.id == id) return &s;
  }
  return nullptr;
}

}  // namespace avaloha::protocol
