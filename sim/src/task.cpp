#include "sim/task.hpp"

namespace avaloha::sim {
namespace {

// Each rule is the authors' sequence of ifs, later stages overriding earlier ones
// (avaloha_facts.md 4.1-4.5): a stage can be reached without the ones before it.

// ---- peg insertion
enum Peg { kPegLeft, kPegRight, kPegPeg, kPegHole, kPegPin, kPegTable };
constexpr GeomGroup kPegGroups[] = {{"left", "left", true}, {"right", "right", true},
                                    {"peg", "peg", false},  {"hole", "hole-", true},
                                    {"pin", "pin", false},  {"table", "table", false}};
int peg_stage(const ContactQuery& c, StageLatch&) {
  const bool left_hole = c.touching(kPegLeft, kPegHole);
  const bool right_peg = c.touching(kPegRight, kPegPeg);
  const bool peg_table = c.touching(kPegPeg, kPegTable);
  const bool hole_table = c.touching(kPegHole, kPegTable);
  int s = 0;
  if (left_hole && right_peg) s = 1;
  if (left_hole && right_peg && !peg_table && !hole_table) s = 2;
  if (c.touching(kPegPeg, kPegHole) && !peg_table && !hole_table) s = 3;
  if (c.touching(kPegPeg, kPegPin)) s = 4;
  return s;
}
constexpr std::string_view kPegStages[] = {"touch", "grasp", "contact", "insert"};
constexpr ObjectStart kPegObjects[] = {{"peg", "peg_joint", 0.1, 0.2, -0.1, 0.1, 0.01, 0.01},
                                       {"hole", "hole_joint", -0.2, -0.1, -0.1, 0.1, 0.021, 0.021}};

// ---- slot insertion
enum Slot { kSlLeft, kSlRight, kSlStick, kSlSlot, kSlPinStick, kSlPinSlot, kSlTable };
constexpr GeomGroup kSlotGroups[] = {
    {"left", "left", true},   {"right", "right", true},          {"stick", "stick", false},
    {"slot", "slot-", true},  {"pin-stick", "pin-stick", false}, {"pin-slot", "pin-slot", false},
    {"table", "table", false}};
int slot_stage(const ContactQuery& c, StageLatch&) {
  const bool both = c.touching(kSlLeft, kSlStick) && c.touching(kSlRight, kSlStick);
  const bool stick_table = c.touching(kSlStick, kSlTable);
  int s = 0;
  if (both) s = 1;
  if (both && !stick_table) s = 2;
  if (c.touching(kSlStick, kSlSlot) && !stick_table) s = 3;
  if (c.touching(kSlPinStick, kSlPinSlot)) s = 4;
  return s;
}
constexpr std::string_view kSlotStages[] = {"touch", "grasp", "contact", "insert"};
constexpr ObjectStart kSlotObjects[] = {{"slot", "slot_joint", -0.05, 0.05, 0.1, 0.15, 0, 0},
                                        {"stick", "stick_joint", -0.08, 0.08, -0.1, 0.0, 0, 0}};

// ---- hook package
enum Hook { kHkLeft, kHkRight, kHkPackage, kHkHook, kHkPinPackage, kHkPinHook, kHkTable };
constexpr GeomGroup kHookGroups[] = {{"left", "left", true},
                                     {"right", "right", true},
                                     {"package", "package-", true},
                                     {"hook", "hook", false},
                                     {"pin-package", "pin-package", false},
                                     {"pin-hook", "pin-hook", false},
                                     {"table", "table", false}};
int hook_stage(const ContactQuery& c, StageLatch&) {
  const bool both = c.touching(kHkLeft, kHkPackage) && c.touching(kHkRight, kHkPackage);
  const bool package_table = c.touching(kHkPackage, kHkTable);
  int s = 0;
  if (both) s = 1;
  if (both && !package_table) s = 2;
  if (c.touching(kHkHook, kHkPackage) && !package_table) s = 3;
  if (c.touching(kHkPinPackage, kHkPinHook)) s = 4;
  return s;
}
constexpr std::string_view kHookStages[] = {"touch", "grasp", "contact", "hook"};
constexpr ObjectStart kHookObjects[] = {{"hook", "hook_joint", -0.1, 0.1, 0.3, 0.3, 0.2, 0.3},
                                        {"package", "package_joint", -0.1, 0.1, 0.0, 0.15, 0, 0}};

// ---- pour test tube
enum Tube { kTbLeft, kTbRight, kTbTube1, kTbTube2, kTbBall, kTbPin, kTbTable };
constexpr GeomGroup kTubeGroups[] = {{"left", "left", true},    {"right", "right", true},
                                     {"tube1", "tube1-", true}, {"tube2", "tube2-", true},
                                     {"ball", "ball", false},   {"pin", "pin", false},
                                     {"table", "table", false}};
int tube_stage(const ContactQuery& c, StageLatch&) {
  const bool held = c.touching(kTbRight, kTbTube1) && c.touching(kTbLeft, kTbTube2);
  const bool on_table = c.touching(kTbTube1, kTbTable) || c.touching(kTbTube2, kTbTable);
  int s = 0;
  if (held) s = 1;
  if (held && !on_table) s = 2;
  if (c.touching(kTbBall, kTbPin)) s = 3;
  return s;
}
constexpr std::string_view kTubeStages[] = {"touch", "grasp", "pour"};
constexpr ObjectStart kTubeObjects[] = {
    {"tube1", "tube1_joint", 0.05, 0.1, -0.05, 0.05, 0, 0},
    {"ball", "ball_joint", 0, 0, 0, 0, 0, 0, 0},  // starts inside tube1
    {"tube2", "tube2_joint", -0.1, -0.05, -0.05, 0.05, 0, 0}};

// ---- thread needle
enum Needle { kNdLeft, kNdRight, kNdNeedle, kNdWall, kNdPinNeedle, kNdPinWall, kNdTable };
constexpr GeomGroup kNeedleGroups[] = {{"left", "left", true},
                                       {"right", "right", true},
                                       {"needle", "needle", false},
                                       {"wall", "wall-", true},
                                       {"pin-needle", "pin-needle", false},
                                       {"pin-wall", "pin-wall", false},
                                       {"table", "table", false}};
int needle_stage(const ContactQuery& c, StageLatch& latch) {
  const bool right = c.touching(kNdRight, kNdNeedle);
  const bool left = c.touching(kNdLeft, kNdNeedle);
  const bool on_table = c.touching(kNdNeedle, kNdTable);
  const bool through = c.touching(kNdPinNeedle, kNdPinWall);
  if (through) latch.threaded = true;
  int s = 0;
  if (right) s = 1;
  if (right && !on_table) s = 2;
  if (c.touching(kNdNeedle, kNdWall) && !on_table) s = 3;
  if (latch.threaded) s = 4;
  if (left && !right && !on_table && !through && latch.threaded) s = 5;
  return s;
}
constexpr std::string_view kNeedleStages[] = {"touch", "grasp", "contact", "through", "thread"};
constexpr ObjectStart kNeedleObjects[] = {{"needle", "needle_joint", 0.15, 0.2, -0.025, 0.1, 0, 0},
                                          {"wall", "wall_joint", -0.025, 0.025, -0.025, 0.1, 0, 0}};

constexpr TaskInfo kTasks[] = {
    {"peg_insertion", "task_peg_insertion.xml",
     "the right arm brings the peg, the left the socket; insert 2 cm", 400, 4, kPegStages,
     kPegGroups, kPegObjects, peg_stage},
    {"slot_insertion", "task_slot_insertion.xml", "both arms lower the stick into the slot", 300, 4,
     kSlotStages, kSlotGroups, kSlotObjects, slot_stage},
    {"hook_package", "task_hook_package.xml", "lift the package and hang it on the wall hook", 300,
     4, kHookStages, kHookGroups, kHookObjects, hook_stage},
    {"pour_test_tube", "task_pour_test_tube.xml",
     "pour the ball from the right tube into the left one", 350, 3, kTubeStages, kTubeGroups,
     kTubeObjects, tube_stage},
    {"thread_needle", "task_thread_needle.xml",
     "push the needle through the wall and hand it to the left arm", 300, 5, kNeedleStages,
     kNeedleGroups, kNeedleObjects, needle_stage},
};

}  // namespace

std::span<const TaskInfo> all_tasks() noexcept {
  return kTasks;
}

const TaskInfo* find_task(std::string_view name) noexcept {
  for (const auto& t : kTasks) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

std::string_view task_names() noexcept {
  return "peg_insertion, slot_insertion, hook_package, pour_test_tube, thread_needle";
}

SuccessColumns success_columns(const TaskInfo& task) noexcept {
  // Grasp = held and lifted (stage 2); the final column is the last stage.
  return {2, task.stage_names[static_cast<std::size_t>(task.max_stage - 1)]};
}

}  // namespace avaloha::sim
