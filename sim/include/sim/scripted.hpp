// Scripted demonstrations: from a task's randomised start, timed end-effector waypoints for the
// two manipulators (top-down grasps, lift, meet, insert) and a gaze plan for the AV arm that keeps
// the task's point of interest in view, moving ahead of the hands. Data only: the host loop's
// WaypointController and IK stage carry it out.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "sim/world.hpp"

namespace avaloha::sim {

struct PlanPoint {
  double t = 0;  // s
  bool look_at = false;
  std::array<double, 3> pos{};               // gripper_control site (pose) or watched point
  std::array<double, 4> quat{1.0, 0, 0, 0};  // w x y z (pose)
  double gripper = 1.0;                      // 0 closed .. 1 open (pose)
  double distance = 0.3;                     // look-at
};

// Closed-loop alignment, as an operator's eyes do it: between from_t and to_t the hand of `arm`
// is shifted, on the axes in `mask`, until the point `moved_point` of object `moved` sits at the
// point `reference_point` of object `reference` + `offset` (points in the objects' own frames,
// offset in the world's; object poses as the simulation reports them).
struct Alignment {
  static constexpr int kHand = -1;  // `moved`: the arm's own gripper_control site (a hand that
                                    // follows an object, e.g. a rolling ball it is to pick up)
  // `moved`: the lowest point of the arm's fingers (moved_point unused), to keep them just clear
  // of the table while they close on something small on it.
  static constexpr int kFingers = -2;
  static constexpr int kWorld = -1;  // `reference`: the world frame (the table top is z = 0)
  double from_t = 0, to_t = 0;
  int arm = 0;
  int moved = 0, reference = 1;
  std::array<double, 3> offset{};
  std::array<double, 3> moved_point{}, reference_point{};
  // Non-zero: a direction in the reference's frame along which the moved point may go freely
  // (it is kept on the line through the reference point, e.g. on a hook).
  std::array<double, 3> free_axis{};
  std::array<bool, 3> mask{false, true, true};
  double gain = 0.3;  // of the remaining error per tick
  // After to_t the shift stays as it was then, to the plan's end: a hand that has closed on what
  // it followed does not jump back by the shift.
  bool keep = false;
};

struct DemoPlan {
  std::array<std::vector<PlanPoint>, 3> arms;  // left, right, middle (loop order)
  std::vector<Alignment> alignments;
  double duration = 0;  // s, the last waypoint
  // From `held_from` on, each hand holds its object (`holds`: the task object's index, -1: that
  // hand holds nothing then): a takeover that finds them held goes on from there.
  double held_from = 0;
  std::array<int, 2> holds{-1, -1};
  // A pause, the hands kept as they are, while something comes to rest (a ball still falling or
  // rolling out of a tube): the plan from the state after it follows, and it is not a try.
  bool settle = false;
  // A step on the way (a tube straightened in the hand): likewise no try, the plan from the state
  // after it follows.
  bool step = false;
  // Checked every tick while the plan runs (not allocating; a plain function so that a plan
  // stays copyable): true means the world has changed under the plan (the ball spilled onto the
  // table mid-pour) and the demonstrator plans again from there at once, no try.
  bool (*replan_if)(const World&) = nullptr;
};

// A manipulator as it is now, for a plan from the current state.
struct HandState {
  std::array<double, 3> pos{};               // gripper_control site
  std::array<double, 4> quat{1.0, 0, 0, 0};  // w x y z
  double gripper = 1.0;                      // 0 closed .. 1 open (measured)
  int holds = -1;  // the task object (index) in both fingers while closed; -1: none
};
std::array<HandState, 2> hand_states(const World& world);

// The first part of a takeover from any state (the demonstrator as a DAgger expert): each hand
// puts down what it holds where it is (turned upright first for the tasks grasped from the
// side), opens and backs off 10 cm up (to 25 cm over the table at least); the camera looks
// between the objects. The task's plan
// from where the objects then lie (plan_demo) finishes the task.
DemoPlan plan_release(const World& world);

// True for the tasks a demonstrator exists for.
bool has_demonstrator(std::string_view task) noexcept;
// The plan for the world's current (just reset) state; throws SimError for a task without one.
DemoPlan plan_demo(const World& world);

}  // namespace avaloha::sim
