// Scripted demonstrators. Frames: world, metres; the table top is z = 0. The manipulators'
// gripper_control site at q = 0 has axes x -> +y, y -> -x, z -> +z (avaloha_facts 1.9); the left
// gripper points along the site's -y, the right along its +y.
#include "sim/scripted.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <tuple>
#include <vector>

namespace avaloha::sim {
namespace {

using Vec3 = std::array<double, 3>;

std::array<double, 4> quat_of(const double (&m)[9]) {
  mjtNum q[4];
  mju_mat2Quat(q, m);
  return {q[0], q[1], q[2], q[3]};
}

// Gripper pointing straight down, fingers closing along world y; `yaw` turns it about world z.
std::array<double, 4> down(bool left, double yaw = 0) {
  // Columns of the site frame: left x=(0,1,0) y=(0,0,1) z=(1,0,0); right x=(0,1,0) y=(0,0,-1)
  // z=(-1,0,0): a quarter turn about world y from q = 0, down instead of forward.
  const double c = std::cos(yaw), s = std::sin(yaw);
  const Vec3 x = {-s, c, 0};
  const Vec3 z = left ? Vec3{c, s, 0} : Vec3{-c, -s, 0};
  const Vec3 y = left ? Vec3{0, 0, 1} : Vec3{0, 0, -1};
  const double m[9] = {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};  // row-major
  return quat_of(m);
}

// Gripper pointing toward the other arm and `alpha` below level (pi/2: straight down, as
// down(left)), fingers closing along world y.
std::array<double, 4> tilted(bool left, double alpha) {
  const double h = left ? 1.0 : -1.0;
  const Vec3 p = {h * std::cos(alpha), 0, -std::sin(alpha)};  // the way the fingers point
  const Vec3 x = {0, 1, 0};
  const Vec3 y = left ? Vec3{-p[0], -p[1], -p[2]} : p;  // the left points along -y, the right +y
  const Vec3 z = {x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]};
  const double m[9] = {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};
  return quat_of(m);
}

// Gripper level, pointing at the other arm (+x for the left, -x for the right), fingers closing
// along world y: the orientation of q = 0.
std::array<double, 4> level() {
  const double m[9] = {0, -1, 0, 1, 0, 0, 0, 0, 1};  // columns x=(0,1,0) y=(-1,0,0) z=(0,0,1)
  return quat_of(m);
}

// Level, as level(), then rolled by `roll` about the gripper's own pointing axis.
std::array<double, 4> level_rolled(bool left, double roll) {
  const double c = std::cos(roll), sn = std::sin(roll);
  // Site axes at q = 0: x=(0,1,0), y=(-1,0,0), z=(0,0,1); the pointing axis is -y (left) or +y
  // (right) of the site, i.e. world +x / -x; rolling turns x and z about it.
  const double sg = left ? 1.0 : -1.0;
  const Vec3 x = {0, c, sg * sn}, z = {0, -sg * sn, c};
  const Vec3 y = {-1, 0, 0};
  const double m[9] = {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};
  return quat_of(m);
}

// `q` (w x y z) turned by `yaw` about world z.
std::array<double, 4> yawed(const std::array<double, 4>& q, double yaw) {
  if (yaw == 0) return q;
  const double z[4] = {std::cos(yaw / 2), 0, 0, std::sin(yaw / 2)};
  std::array<double, 4> out;
  mju_mulQuat(out.data(), z, q.data());
  return out;
}

// How far an object lying flat is turned about z (its x axis' heading), folded into
// (-pi/2, pi/2]: the grasps are symmetric under a half turn. 0 below a milliradian, so a plan from
// the reset state is the one it always was. A demonstrator taking over from a disturbed state
// grasps along the object as it lies and turns it square while it carries it.
double flat_yaw(const Pose& p) {
  const auto& q = p.quat;
  double yaw = std::atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] * q[2] + q[3] * q[3]));
  if (yaw > M_PI / 2) yaw -= M_PI;
  if (yaw <= -M_PI / 2) yaw += M_PI;
  return std::abs(yaw) < 1e-3 ? 0.0 : yaw;
}

// `v` turned by `yaw` about z.
std::array<double, 3> turned(const std::array<double, 3>& v, double yaw) {
  if (yaw == 0) return v;
  const double c = std::cos(yaw), s = std::sin(yaw);
  return {c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]};
}

struct ArmScript {
  std::vector<PlanPoint>* out;
  bool left;
  double t = 0;
  bool side = false;   // level grasps (from the side) instead of top-down ones
  double roll = 0;     // with `side`: the gripper rolled about its pointing axis
  double heading = 0;  // with `side`: the level grasp turned about world z
  void at(double dt, const Vec3& p, double gripper, double yaw = 0) {
    t += dt;
    PlanPoint w;
    w.t = t;
    w.pos = p;
    w.quat =
        side ? yawed(roll != 0 ? level_rolled(left, roll) : level(), heading) : down(left, yaw);
    w.gripper = gripper;
    out->push_back(w);
  }
};

void look(std::vector<PlanPoint>& out, double t, const Vec3& p, double distance) {
  PlanPoint w;
  w.t = t;
  w.look_at = true;
  w.pos = p;
  w.distance = distance;
  out.push_back(w);
}

Vec3 add(const Vec3& a, const Vec3& b) {
  return {a[0] + b[0], a[1] + b[1], a[2] + b[2]};
}

// Distance from the gripper_control site to the middle of the finger pads, along the gripper.
constexpr double kReach = 0.14;

DemoPlan peg_insertion(const World& w) {
  const Vec3 peg_p = w.object_pose(0).pos, hole_p = w.object_pose(1).pos;
  const double peg_yaw = flat_yaw(w.object_pose(0)), hole_yaw = flat_yaw(w.object_pose(1));
  DemoPlan plan;
  ArmScript L{&plan.arms[0], true}, R{&plan.arms[1], false};
  // Each object is taken near its outer end, so the hands stay apart when the two meet: the peg
  // 3.5 cm from its +x end, the socket 3 cm from its -x end (both are 12 cm long, along x).
  const Vec3 peg_grip = {0.025, 0, 0}, hole_grip = {-0.03, 0, 0};
  const Vec3 peg_at = add(peg_p, turned(peg_grip, peg_yaw));
  const Vec3 hole_at = add(hole_p, turned(hole_grip, hole_yaw));
  const double lift = 0.1;
  R.at(1.0, add(peg_at, {0, 0, kReach + 0.08}), 1.0, peg_yaw);
  L.at(1.0, add(hole_at, {0, 0, kReach + 0.10}), 1.0, hole_yaw);
  R.at(0.8, add(peg_at, {0, 0, kReach}), 1.0, peg_yaw);
  L.at(0.8, add(hole_at, {0, 0, kReach}), 1.0, hole_yaw);
  R.at(0.6, add(peg_at, {0, 0, kReach}), 0.0, peg_yaw);
  L.at(0.6, add(hole_at, {0, 0, kReach}), 0.0, hole_yaw);
  R.at(0.8, add(peg_at, {0, 0, kReach + lift}), 0.0, peg_yaw);
  L.at(0.8, add(hole_at, {0, 0, kReach + lift}), 0.0, hole_yaw);
  plan.held_from = R.t;
  plan.holds = {1, 0};  // the left the socket, the right the peg
  // Meet: the socket's centre at `socket`, the peg on its axis, 6 cm clear of the mouth.
  const Vec3 socket = {-0.06, 0.0, lift + 0.02};
  const Vec3 left_site = add(add(socket, hole_grip), {0, 0, kReach});
  auto right_site = [&](double peg_centre_dx) {
    return add(add(socket, {peg_centre_dx, 0, 0}), add(peg_grip, {0, 0, kReach}));
  };
  L.at(1.2, left_site, 0.0);
  R.at(1.2, right_site(0.18), 0.0);
  L.at(0.6, left_site, 0.0);
  R.at(0.6, right_site(0.17), 0.0);
  // From the meeting on, the right hand lines the peg up with the socket's axis (y and z).
  Alignment align;
  align.from_t = R.t - 0.6;
  align.arm = 1;
  align.moved = 0;
  align.reference = 1;
  plan.alignments.push_back(align);
  // Insert: the peg's near end 2.5 cm into the socket reaches the pin (2 cm in).
  L.at(1.4, left_site, 0.0);
  R.at(1.4, right_site(0.095), 0.0);
  L.at(0.8, left_site, 0.0);
  R.at(0.8, right_site(0.095), 0.0);
  // The last push is closed loop in depth too: a socket knocked along in the left hand sits
  // off where the plan put it, and the peg must still reach the pin.
  Alignment depth;
  depth.from_t = R.t - 0.8;
  depth.to_t = 1e9;  // through the tail, as below
  depth.arm = 1;
  depth.moved = 0;
  depth.reference = 1;
  depth.offset = {0.09, 0, 0};
  depth.mask = {true, false, false};
  plan.alignments.push_back(depth);
  // Gaze: the peg while the right hand takes it, the socket while the left does, then the mouth
  // of the socket, where the insertion happens; each look starts before the hands get there.
  auto& M = plan.arms[2];
  look(M, 0.0, peg_p, 0.35);
  look(M, 1.2, peg_p, 0.35);
  look(M, 2.0, hole_p, 0.35);
  look(M, 3.0, add(socket, {0.06, 0, 0}), 0.3);
  look(M, 5.5, add(socket, {0.06, 0, 0}), 0.25);
  plan.duration = std::max(L.t, R.t);
  // Through the tail: letting go of the shift there would jerk the peg off the socket's axis, and
  // the pin, where the socket sits off the plan's line in the hand.
  plan.alignments.front().to_t = 1e9;
  return plan;
}

// Both hands take the stick near its ends, lift it, carry it over the slot and lower it in; from
// the carry on, both hands line the stick up with the slot (x and y) together.
DemoPlan slot_insertion(const World& w) {
  const Vec3 slot_p = w.object_pose(0).pos, stick_p = w.object_pose(1).pos;
  const double yaw = flat_yaw(w.object_pose(1));  // the stick's
  DemoPlan plan;
  ArmScript L{&plan.arms[0], true}, R{&plan.arms[1], false};
  const double grip_dx = 0.13;  // from the stick's centre; it is 34 cm long
  const double grip_z = 0.03;   // the pads on the stick's upper part (it is 4 cm tall)
  const Vec3 lg = {-grip_dx, 0, grip_z}, rg = {grip_dx, 0, grip_z};
  const Vec3 lt = turned(lg, yaw), rt = turned(rg, yaw);  // along the stick as it lies
  const double above = 0.1, carry = 0.1;
  L.at(1.0, add(add(stick_p, lt), {0, 0, kReach + above}), 1.0, yaw);
  R.at(1.0, add(add(stick_p, rt), {0, 0, kReach + above}), 1.0, yaw);
  L.at(0.8, add(add(stick_p, lt), {0, 0, kReach}), 1.0, yaw);
  R.at(0.8, add(add(stick_p, rt), {0, 0, kReach}), 1.0, yaw);
  L.at(0.6, add(add(stick_p, lt), {0, 0, kReach}), 0.0, yaw);
  R.at(0.6, add(add(stick_p, rt), {0, 0, kReach}), 0.0, yaw);
  L.at(0.8, add(add(stick_p, lt), {0, 0, kReach + carry}), 0.0, yaw);
  R.at(0.8, add(add(stick_p, rt), {0, 0, kReach + carry}), 0.0, yaw);
  plan.held_from = L.t;
  plan.holds = {1, 1};  // both the stick
  const double carry_from = L.t;
  L.at(1.4, add(add(slot_p, lg), {0, 0, kReach + carry}), 0.0);
  R.at(1.4, add(add(slot_p, rg), {0, 0, kReach + carry}), 0.0);
  L.at(0.6, add(add(slot_p, lg), {0, 0, kReach + carry}), 0.0);
  R.at(0.6, add(add(slot_p, rg), {0, 0, kReach + carry}), 0.0);
  // Lower: the stick's bottom to the table, its pin onto the slot's.
  L.at(1.4, add(add(slot_p, lg), {0, 0, kReach + 0.004}), 0.0);
  R.at(1.4, add(add(slot_p, rg), {0, 0, kReach + 0.004}), 0.0);
  L.at(0.6, add(add(slot_p, lg), {0, 0, kReach + 0.004}), 0.0);
  R.at(0.6, add(add(slot_p, rg), {0, 0, kReach + 0.004}), 0.0);
  const double release = L.t;
  // Let go and step back: the stick settles on its pin in the slot.
  L.at(0.6, add(add(slot_p, lg), {0, 0, kReach + 0.004}), 1.0);
  R.at(0.6, add(add(slot_p, rg), {0, 0, kReach + 0.004}), 1.0);
  L.at(0.8, add(add(slot_p, lg), {0, 0, kReach + 0.08}), 1.0);
  R.at(0.8, add(add(slot_p, rg), {0, 0, kReach + 0.08}), 1.0);
  for (int arm : {0, 1}) {
    Alignment a;
    a.from_t = carry_from + 1.0;
    a.to_t = release;
    a.arm = arm;
    a.moved = 1;      // the stick
    a.reference = 0;  // the slot
    a.mask = {true, true, false};
    plan.alignments.push_back(a);
  }
  auto& M = plan.arms[2];
  look(M, 0.0, add(stick_p, {0, 0, 0.02}), 0.4);
  look(M, 2.4, add(stick_p, {0, 0, 0.02}), 0.4);
  look(M, 3.4, add(slot_p, {0, 0, 0.03}), 0.35);
  look(M, 6.0, add(slot_p, {0, 0, 0.02}), 0.3);
  plan.duration = std::max(L.t, R.t);
  return plan;
}

// Both hands take the package by its two side edges (level, from the side), lift its handle loop
// in front of the hook's tip, slide it along the hook toward the wall and let go (the loop's top
// bar drops onto the hook). The hook rises toward the robots at 15.5 deg (axis (0, -0.964, 0.268)
// from the wall).
DemoPlan hook_package(const World& w) {
  const Vec3 hook_p = w.object_pose(0).pos, pkg_p = w.object_pose(1).pos;
  const double pkg_yaw = flat_yaw(w.object_pose(1));
  DemoPlan plan;
  ArmScript L{&plan.arms[0], true}, R{&plan.arms[1], false};
  L.side = R.side = true;
  // The pads 1.5 cm inside each side edge (the box is 10 cm wide), at its mid-height.
  const double inset = 0.05 - 0.015 + kReach;
  const Vec3 lg = {-inset, -0.01, 0.05}, rg = {inset, -0.01, 0.05};
  // Taken along its sides as it lies (turned, after a disturbance), squared up once lifted.
  auto take = [&](double dt, const Vec3& package, double grip, double spread) {
    L.heading = R.heading = pkg_yaw;
    L.at(dt, add(package, turned(add(lg, {-spread, 0, 0}), pkg_yaw)), grip);
    R.at(dt, add(package, turned(add(rg, {spread, 0, 0}), pkg_yaw)), grip);
    L.heading = R.heading = 0;
  };
  const Vec3 loop = {0, -0.01, 0.11};    // the handle loop's centre, in the package's frame
  const Vec3 axis = {0, -0.964, 0.268};  // the hook's, toward the robots
  auto along = [&](double s) {           // a point on the hook's axis, s from its centre
    return Vec3{hook_p[0] + axis[0] * s, hook_p[1] + axis[1] * s, hook_p[2] + axis[2] * s};
  };
  auto package_at = [&](const Vec3& p) {
    return Vec3{p[0] - loop[0], p[1] - loop[1], p[2] - loop[2]};
  };
  auto hands = [&](double dt, const Vec3& package, double grip, double spread = 0) {
    L.at(dt, add(add(package, lg), {-spread, 0, 0}), grip);
    R.at(dt, add(add(package, rg), {spread, 0, 0}), grip);
  };
  take(1.0, add(pkg_p, {0, 0, 0.1}), 1.0, 0.06);  // above its sides, 6 cm out
  take(0.6, pkg_p, 1.0, 0.06);                    // down beside it
  take(0.6, pkg_p, 1.0, 0);
  take(0.6, pkg_p, 0.0, 0);
  take(0.6, add(pkg_p, {0, 0, 0.05}), 0.0, 0);
  plan.held_from = L.t;
  plan.holds = {1, 1};  // both the package
  // In front of the tip, the loop on the hook's line there; then along the hook toward the wall.
  // From here on both hands keep the loop's middle on the hook's axis (closed loop: the package
  // sags and slips in the hands); letting go drops the loop's top bar 4 mm onto the hook.
  const Vec3 tip = along(0.11);
  const Vec3 front = along(0.16);
  const double align_from = L.t;
  hands(1.6, package_at(front), 0.0);
  hands(0.4, package_at(front), 0.0);
  const Vec3 on = along(0.03);
  hands(1.4, package_at(on), 0.0);
  hands(0.6, package_at(on), 0.0);
  hands(0.6, package_at(on), 1.0);
  for (int arm : {0, 1}) {
    Alignment a;
    a.from_t = align_from;
    a.to_t = L.t;
    a.arm = arm;
    a.moved = 1;  // the package's handle loop
    a.moved_point = loop;
    a.reference = 0;  // on the hook's axis
    a.free_axis = axis;
    a.mask = {true, true, true};
    plan.alignments.push_back(a);
  }
  hands(0.8, package_at(on), 1.0, 0.06);
  // From further back than for the other tasks: the package sits under the AV arm's base, and a
  // close look would put the arm in the hands' way.
  auto& M = plan.arms[2];
  look(M, 0.0, add(pkg_p, {0, 0, 0.12}), 0.6);
  look(M, 3.0, add(pkg_p, {0, 0, 0.12}), 0.6);
  look(M, 3.2, tip, 0.45);
  look(M, 6.0, along(0.04), 0.4);
  plan.duration = std::max(L.t, R.t);
  return plan;
}

// One waypoint with a given orientation (ArmScript's are the task's fixed ones).
void point(std::vector<PlanPoint>& out, double& t, double dt, const Vec3& p,
           const std::array<double, 4>& q, double gripper) {
  t += dt;
  PlanPoint w;
  w.t = t;
  w.pos = p;
  w.quat = q;
  w.gripper = gripper;
  out.push_back(w);
}

// A world point in an object's frame.
Vec3 local_point(const Pose& pose, const Vec3& p) {
  const Vec3 d = {p[0] - pose.pos[0], p[1] - pose.pos[1], p[2] - pose.pos[2]};
  double inv[4] = {pose.quat[0], -pose.quat[1], -pose.quat[2], -pose.quat[3]};
  Vec3 out;
  mju_rotVecQuat(out.data(), d.data(), inv);
  return out;
}
// How far an object's own z axis is from pointing up: 1 upright, 0 lying, -1 upside down.
double upright(const Pose& p) {
  return world_point({{0, 0, 0}, p.quat}, {0, 0, 1})[2];
}

constexpr Vec3 kBallCentre = {0, 0, 0.04};  // in the ball body's frame
// Inside a tube: the ball's centre within its walls (inner half width 1.15 cm), up to its mouth.
bool inside_tube(const World& w, std::size_t tube) {
  const Vec3 c = local_point(w.object_pose(tube), world_point(w.object_pose(1), kBallCentre));
  return std::abs(c[0]) < 0.016 && std::abs(c[1]) < 0.016 && c[2] > -0.002 && c[2] < 0.11;
}

// A short pause, each hand kept where it is, holding what it holds.
DemoPlan settle(const std::array<HandState, 2>& hands) {
  DemoPlan plan;
  plan.settle = true;
  plan.duration = 0.4;
  for (std::size_t s = 0; s < 2; ++s) {
    for (const double t : {0.0, plan.duration}) {
      PlanPoint p;
      p.t = t;
      p.pos = hands[s].pos;
      p.quat = hands[s].quat;
      p.gripper = hands[s].holds >= 0 ? 0.0 : 1.0;
      plan.arms[s].push_back(p);
    }
    plan.holds[s] = hands[s].holds;
  }
  return plan;
}

// The ball out of both tubes, down on the table.
bool ball_on_table(const World& w) {
  return !inside_tube(w, 0) && !inside_tube(w, 2) &&
         world_point(w.object_pose(1), kBallCentre)[2] <= 0.02;
}

// The pick missed: a hand has closed on nothing while the ball still lies on the table. Carried
// on, the empty fingers knocked tube2 over; the demonstrator takes the ball again at once.
bool pinch_missed(const World& w) {
  if (!ball_on_table(w)) return false;
  const auto hands = hand_states(w);
  for (const HandState& h : hands)
    if (h.holds < 0 && h.gripper < 0.25) return true;
  return false;
}

// The ball out of both tubes (a tube dropped mid-pour spills it, and in this model it rolls on
// over the table until it falls off: no rolling resistance, the authors' armature a flywheel):
// a hand comes down over it from above, following it as it rolls, pinches it, and drops it into
// tube2. Tube2 is either standing on the table (the nearer hand picks the ball) or upright in the
// left hand, which then keeps it (the right picks): put down beside a tube lying on the table it
// may fall over. Stage 3 is the ball in tube2, held or not.
DemoPlan pour_spilled_ball(const World& w, const std::array<HandState, 2>& hands,
                           bool left_keeps_tube2) {
  const Vec3 ball = world_point(w.object_pose(1), kBallCentre);
  const Vec3 v = w.object_point_velocity(1, kBallCentre);
  Pose tube2 = w.object_pose(2);
  const double lowered = left_keeps_tube2 ? std::max(0.0, tube2.pos[2] - 0.003) : 0.0;
  // Kept, it goes down where its foot clears tube1 lying (axis 5 cm off its body: two 2 cm half
  // widths and 1 cm; lowered straight down onto it, tube2 flipped it up) and where the ball will
  // be taken (7 cm: a finger beside a ball 1 cm from tube2's wall came down on its rim): the
  // nearest such spot within 8 cm, else straight down.
  Vec3 aside = {0, 0, 0};
  if (left_keeps_tube2) {
    const Pose t1 = w.object_pose(0);
    const bool lying = upright(t1) < 0.5;
    const Vec3 taken = {ball[0] + v[0] * 2.3, ball[1] + v[1] * 2.3, 0};
    auto clear = [&](const Vec3& at) {
      if (std::hypot(at[0] - taken[0], at[1] - taken[1]) < 0.07) return false;
      if (!lying) return true;
      const Vec3 c = local_point(t1, at);
      const Vec3 on = world_point(t1, {0, 0, std::clamp(c[2], 0.0, 0.1)});
      return std::hypot(at[0] - on[0], at[1] - on[1]) >= 0.05;
    };
    bool found = clear(tube2.pos);
    for (int r = 1; r <= 4 && !found; ++r)
      for (int k = 0; k < 16 && !found; ++k) {
        const double angle = k * M_PI / 8;
        const Vec3 d = {0.02 * r * std::cos(angle), 0.02 * r * std::sin(angle), 0};
        if (clear(add(tube2.pos, d))) {
          aside = d;
          found = true;
        }
      }
  }
  tube2.pos = add(tube2.pos, aside);
  tube2.pos[2] -= lowered;  // where it will be
  const bool left = !left_keeps_tube2 && ball[0] < 0;
  DemoPlan plan;
  auto& hand = plan.arms[left ? 0 : 1];
  double now = 0;  // the hand's plan time
  // From above, a rolling ball is where it was plus its speed times the time to get there.
  auto ahead = [&](double t, double z) { return Vec3{ball[0] + v[0] * t, ball[1] + v[1] * t, z}; };
  // The hand is tilted, the fingers toward the other arm: straight down over the middle of the
  // table it is out of reach (a centimetre or two off, and turned). The ball is pinched kBall
  // along the fingers from the site, 3.5 mm short of the tips.
  constexpr double kBall = kReach + 0.004;
  // The fingers' way is kept toward the other arm (turned about the vertical, the wrist would
  // run into its limits over the middle) and they close along world y, level. Rolled about
  // their way, to close across the line to a tube nearby, one finger went up to 3 cm under the
  // other: it came down on the table while the pinch was still over the ball, and its friction
  // held the hand there (pour recovery, AVALOHA_RECOVERY_SEEDS=16: 33 to 35 of 48 states rolled,
  // whatever the opening; 40 level and open 0.5).
  auto pose = [&](double dt, const Vec3& b, double alpha, double gripper, double reach) {
    const Vec3 p = {(left ? 1.0 : -1.0) * std::cos(alpha), 0, -std::sin(alpha)};
    const Vec3 site = {b[0] - reach * p[0], b[1] - reach * p[1], b[2] - reach * p[2]};
    point(hand, now, dt, site, tilted(left, alpha), gripper);
  };
  // Open 0.5 on the way down: 2.3 cm between the fingers' inner faces, so a ball up to 6 mm off
  // their middle goes between them, and the fingers keep clear of a tube beside the ball (open
  // 0.8, 4.3 cm, they came down on tube2's rim). It closes gently (a pinch, not a squeeze: the
  // 1 cm ball is taken at about 0.36) and the hand holds still while it does, as following a
  // ball it pushes would chase it out of the fingers. Taken 50 deg down: steeper, the arm does
  // not reach the middle of the table (asked for 70 deg it got 51). The pinch reference, kTake
  // along the fingers (1 cm short of their tips), 1.05 cm over the ball's centre: the fingers'
  // lower corners then clear the table and their inner faces still cover the ball's equator,
  // where two vertical faces meet a ball.
  constexpr double kTakeTilt = 50 * M_PI / 180, kCarry = M_PI / 4, kHalfOpen = 0.5;
  constexpr double kPinch = 0.15, kTake = kReach - 0.003;
  const double low = 0.004 + 0.0105;
  // A hand still holding (tube1, empty, mid-pour) lets go of it where it is first: opened to 0.5
  // only, it would close on it tighter.
  const HandState& me = hands[left ? 0 : 1];
  if (me.holds >= 0) point(hand, now, 0.3, me.pos, me.quat, 1.0);
  const double t0 = now;  // the pick's times are from here
  // It hovers 1.5 cm up until the follow has it over the ball, then goes down the rest.
  pose(1.0, ahead(t0 + 1.0, low + 0.07), kTakeTilt, kHalfOpen, kTake);
  pose(0.6, ahead(t0 + 1.6, low + 0.015), kTakeTilt, kHalfOpen, kTake);
  pose(0.3, ahead(t0 + 1.9, low + 0.015), kTakeTilt, kHalfOpen, kTake);
  pose(0.3, ahead(t0 + 2.2, low), kTakeTilt, kHalfOpen, kTake);
  pose(0.1, ahead(t0 + 2.3, low), kTakeTilt, kHalfOpen, kTake);
  const double closed = now;
  pose(0.6, ahead(t0 + 2.3, low), kTakeTilt, kPinch, kTake);
  pose(0.3, ahead(t0 + 2.3, low), kTakeTilt, kPinch, kTake);
  // Straight up first, as it was taken: turning it to carry at once sheared the ball out.
  pose(0.6, ahead(t0 + 2.3, low + 0.05), kTakeTilt, kPinch, kTake);
  const Vec3 mouth = world_point(tube2, {0, 0, 0.1});
  // The ball 4 cm over the mouth when let go (the hand ends up to 2 cm under its aim, this far
  // out), and across 4 cm higher still, the fingers clear of the rim.
  const Vec3 over = add(mouth, {0, 0, 0.04});
  pose(1.0, ahead(t0 + 2.3, over[2] + 0.04), kCarry, kPinch, kBall);
  const double carry = now;
  // Across slowly: carried at 25 cm/s, a ball taken far out slipped from the pinch.
  pose(2.0, add(over, {0, 0, 0.04}), kCarry, kPinch, kBall);
  pose(0.6, over, kCarry, kPinch, kBall);
  pose(0.4, over, kCarry, kPinch, kBall);
  const double drop = now;
  pose(0.4, over, kCarry, 1.0, kBall);
  pose(0.8, add(over, {0, 0, 0.06}), kCarry, 1.0, kBall);
  // The other hand stays where it is; keeping tube2, it first lowers it onto the table (where
  // its mouth is in reach of a hand with the ball) and holds it there.
  const HandState& other = hands[left ? 1 : 0];
  auto& O = plan.arms[left ? 1 : 0];
  Vec3 at = other.pos;
  for (const double t : {0.0, 1.2, now}) {
    if (t > 0 && left_keeps_tube2) at = add(other.pos, {aside[0], aside[1], -lowered});
    PlanPoint p;
    p.t = t;
    p.pos = at;
    p.quat = other.quat;
    p.gripper = left_keeps_tube2 ? 0.0 : 1.0;
    O.push_back(p);
  }
  if (left_keeps_tube2) plan.holds = {2, -1};  // held_from 0: no release first
  Alignment follow;  // the pinch over the ball until the hand closes on it
  follow.from_t = 0;
  follow.to_t = closed;
  follow.arm = left ? 0 : 1;
  follow.moved = Alignment::kHand;
  follow.moved_point = {0, left ? -kTake : kTake, 0};  // the pinch, in the site's frame
  follow.reference = 1;
  follow.reference_point = kBallCentre;
  follow.mask = {true, true, false};
  follow.gain = 0.5;
  follow.keep = true;
  plan.alignments.push_back(follow);
  // From halfway down to the pinch, the fingers' lowest point 2 mm over the table, in closed
  // loop: the hand's height is a centimetre or two off far out over the table, and fingers on
  // the table dragged and held the hand while the ball rolled on.
  Alignment clear;
  clear.from_t = t0 + 2.0;
  clear.to_t = closed + 0.6;
  clear.arm = follow.arm;
  clear.moved = Alignment::kFingers;
  clear.reference = Alignment::kWorld;
  clear.reference_point = {0, 0, 0.002};
  clear.mask = {false, false, true};
  clear.gain = 0.3;
  clear.keep = true;  // through the lift
  plan.alignments.push_back(clear);
  Alignment into = follow;  // the ball over tube2's mouth before it is let go
  into.from_t = carry + 0.8;
  into.to_t = drop;
  into.moved = 1;
  into.moved_point = kBallCentre;
  into.reference = 2;
  into.reference_point = {0, 0, 0.1};
  into.gain = 0.3;
  into.keep = true;  // through the opening
  plan.alignments.push_back(into);
  auto& M = plan.arms[2];
  look(M, 0.0, ahead(t0 + 1.0, 0.0), 0.6);
  look(M, closed, ahead(t0 + 2.3, 0.0), 0.6);
  look(M, carry + 0.6, mouth, 0.6);
  plan.duration = now;
  plan.replan_if = pinch_missed;
  return plan;
}

// Mid-pour, both hands holding their tubes, the ball has spilled onto the table (an arm pushed
// tips it out; it rolls off the table within seconds): the pour plan gives way at once to the
// pick, the right hand letting go of the empty tube1 where it is.
bool spilled_mid_pour(const World& w) {
  if (!ball_on_table(w)) return false;
  const auto hands = hand_states(w);
  return hands[0].holds == 2 && hands[1].holds == 0;
}

// Tube2 tilted in the left hand (knocked, or an arm pushed) while the ball lies spilled: a ball
// dropped from above would not go in. The hand turns about the pads (at tube2's centre of mass)
// by the rotation that stands the tube's axis up, and holds it there.
DemoPlan straighten_tube2(const World& w, const std::array<HandState, 2>& hands) {
  constexpr double kCom = 0.043;  // the pads, from tube2's bottom
  const Pose tube2 = w.object_pose(2);
  const Vec3 axis = world_point({{0, 0, 0}, tube2.quat}, {0, 0, 1});
  Vec3 turn = {axis[1], -axis[0], 0};  // axis x up: turning about it stands the tube up
  const double s = std::hypot(turn[0], turn[1]);
  const double angle = std::atan2(s, axis[2]);
  DemoPlan plan;
  plan.step = true;
  plan.duration = 1.4;
  const Vec3 pivot = world_point(tube2, {0, 0, kCom});
  std::array<double, 4> fix = {1, 0, 0, 0}, quat = hands[0].quat;
  Vec3 site = hands[0].pos;
  if (s > 1e-9) {
    turn = {turn[0] / s, turn[1] / s, 0};
    mju_axisAngle2Quat(fix.data(), turn.data(), angle);
    mju_mulQuat(quat.data(), fix.data(), hands[0].quat.data());
    const Vec3 arm = {site[0] - pivot[0], site[1] - pivot[1], site[2] - pivot[2]};
    site = add(pivot, world_point({{0, 0, 0}, fix}, arm));
  }
  for (std::size_t a = 0; a < 2; ++a) {
    for (const double t : {0.0, 1.0, plan.duration}) {
      PlanPoint p;
      p.t = t;
      p.pos = a == 0 && t > 0 ? site : hands[a].pos;
      p.quat = a == 0 && t > 0 ? quat : hands[a].quat;
      p.gripper = hands[a].holds >= 0 ? 0.0 : 1.0;
      plan.arms[a].push_back(p);
    }
    plan.holds[a] = hands[a].holds;
  }
  look(plan.arms[2], 0.0, pivot, 0.45);
  return plan;
}

// Each hand takes its tube level from the side, the pads at its centre of mass (so it swings
// less about them), and lifts it. The left holds tube2 upright; the right rolls tube1 over,
// its mouth just over tube2's, and pours slowly, as a hand does: the ball rolls (slowly, its
// joint's armature) below a slope of about 31 deg and slides fast above, so tube1 is held at
// 110 deg (20 deg below level) until the ball has crept out over the lip and dropped, then tipped
// to 150 deg for what is left. From 90 deg on the right hand keeps tube1's mouth over tube2's in
// closed loop (all three axes), to the end.
DemoPlan pour_test_tube(const World& w) {
  // Spilled (out of tube1, or in it while it tips or lies), and tube2 upright where a ball
  // dropped from above goes in: the ball is picked up once it lies on the table.
  const bool in_tube1 = inside_tube(w, 0) && upright(w.object_pose(0)) > 0.9;
  if (!inside_tube(w, 0) && !inside_tube(w, 2) && upright(w.object_pose(2)) <= 0.95 &&
      w.object_pose(2).pos[2] > 0.01) {
    const auto hands = hand_states(w);
    if (hands[0].holds == 2) return straighten_tube2(w, hands);
  }
  if (!in_tube1 && !inside_tube(w, 2) && upright(w.object_pose(2)) > 0.95) {
    const auto hands = hand_states(w);
    const bool kept = hands[0].holds == 2 && hands[1].holds < 0;
    if (kept || w.object_pose(2).pos[2] < 0.01 || spilled_mid_pour(w)) {
      const Vec3 v = w.object_point_velocity(1, kBallCentre);
      const double z = world_point(w.object_pose(1), kBallCentre)[2];
      // Still falling, or rolling out of a tube lying on the table: wait for it. A ball that
      // lies still up high is in a tube caught in an open hand: no wait, the plan takes it on.
      const double speed = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
      if ((z > 0.02 && speed > 0.01) || std::abs(v[2]) > 0.02 ||
          (inside_tube(w, 0) && std::hypot(v[0], v[1]) > 0.003))
        return settle(hands);
      if (!inside_tube(w, 0)) return pour_spilled_ball(w, hands, hands[0].holds == 2);
    }
  }
  const Vec3 t1 = w.object_pose(0).pos, t2 = w.object_pose(2).pos;  // tube1, ball, tube2
  DemoPlan plan;
  ArmScript L{&plan.arms[0], true}, R{&plan.arms[1], false};
  L.side = R.side = true;
  constexpr double kLength = 0.1, kCom = 0.043;  // from the tube's bottom (its body origin)
  const Vec3 lg = {-kReach, 0, kCom}, rg = {kReach, 0, kCom};
  const double out = 0.08;
  L.at(1.0, add(add(t2, lg), {-out, 0, 0.12}), 1.0);
  R.at(1.0, add(add(t1, rg), {out, 0, 0.12}), 1.0);
  L.at(0.6, add(add(t2, lg), {-out, 0, 0}), 1.0);
  R.at(0.6, add(add(t1, rg), {out, 0, 0}), 1.0);
  L.at(0.6, add(t2, lg), 1.0);
  R.at(0.6, add(t1, rg), 1.0);
  L.at(0.6, add(t2, lg), 0.0);
  R.at(0.6, add(t1, rg), 0.0);
  L.at(0.8, add(add(t2, lg), {0, 0, 0.08}), 0.0);
  R.at(0.8, add(add(t1, rg), {0, 0, 0.08}), 0.0);
  plan.held_from = L.t;
  plan.holds = {2, 0};  // the left tube2, the right tube1
  auto between = [](const Vec3& a, const Vec3& b, double f) {
    return Vec3{a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])};
  };
  // Tube2's mouth 3 cm under tube1's, 2 mm on (+y): the ball leaves over the lip, rolling.
  const Vec3 mouth = {0.02, 0.0, 0.23};  // tube1's mouth while it pours
  const Vec3 entry = {0, 0.002, -0.03};  // tube2's mouth from it
  const Vec3 l_site = add(add(mouth, entry), {-kReach, 0, -(kLength - kCom)});
  // Slowing down at the end: a held tube swings about the pads when the hand stops short.
  const Vec3 l_from = add(add(t2, lg), {0, 0, 0.08});
  L.at(1.2, between(l_from, l_site, 0.85), 0.0);
  L.at(0.8, l_site, 0.0);
  // Tube1's site for a roll and a mouth position: the pads kLength - kCom back from the mouth.
  auto r_site = [&](double roll, const Vec3& m) {
    const double b = kLength - kCom;
    return add(m, {kReach, -b * std::sin(roll), -b * std::cos(roll)});
  };
  // Upright, its mouth back (-y) and up; rolled level with the mouth coming in over the end.
  const Vec3 back = {0, -0.06, 0.06}, near = {0, -0.005, 0.01};
  const Vec3 r_from = add(add(t1, rg), {0, 0, 0.08});
  R.at(1.2, between(r_from, r_site(0, add(mouth, back)), 0.85), 0.0);
  R.at(0.8, r_site(0, add(mouth, back)), 0.0);
  for (double f : {0.25, 0.5, 0.75, 1.0}) {
    R.roll = f * M_PI / 2;
    R.at(0.4, r_site(R.roll, add(mouth, between(back, near, f))), 0.0);
  }
  const double align_from = R.t;
  R.roll = 110 * M_PI / 180;
  R.at(0.8, r_site(R.roll, mouth), 0.0);
  R.at(2.6, r_site(R.roll, mouth), 0.0);
  R.roll = 150 * M_PI / 180;
  R.at(1.0, r_site(R.roll, mouth), 0.0);
  R.at(0.6, r_site(R.roll, mouth), 0.0);
  L.at(R.t - L.t, l_site, 0.0);
  Alignment a;
  a.from_t = align_from;
  a.to_t = 1e9;  // through the tail: letting go of the shift would jerk tube1 over tube2
  a.arm = 1;
  a.moved = 0;  // tube1's mouth
  a.moved_point = {0, 0, kLength};
  a.reference = 2;  // tube2's mouth
  a.reference_point = {0, 0, kLength};
  a.offset = {-entry[0], -entry[1], -entry[2]};
  a.mask = {false, true, true};
  plan.alignments.push_back(a);
  // Sideways (x), the ball rather than the mouth's middle goes over tube2's: a tube leaning a
  // degree or two in the hand runs the ball out along a corner, up to 9 mm off the middle.
  a.moved = 1;
  a.moved_point = {0, 0, 0.04};  // the ball's centre in its body's frame
  a.mask = {true, false, false};
  plan.alignments.push_back(a);
  auto& M = plan.arms[2];
  look(M, 0.0, add(t1, {0, 0, 0.08}), 0.45);
  look(M, 2.0, add(t2, {0, 0, 0.08}), 0.45);
  look(M, 3.6, mouth, 0.36);
  look(M, align_from, add(mouth, {0, 0, -0.015}), 0.31);
  plan.duration = std::max(L.t, R.t);
  plan.replan_if = spilled_mid_pour;
  return plan;
}

// The right hand takes the needle near its +x end (top-down), lifts it to the height of the
// wall's hole and pushes it in until its middle is in the wall; the left hand takes the end that
// came through, the right lets go and backs off, and the left pulls it the rest of the way.
// The hole is 3 x 3 cm and the needle 2 x 2 cm: from the approach on, the hand holding it lines
// it up with the hole (y and z) in closed loop, as for the peg.
DemoPlan thread_needle(const World& w) {
  const Vec3 needle_p = w.object_pose(0).pos, wall_p = w.object_pose(1).pos;
  const double needle_yaw = flat_yaw(w.object_pose(0));
  DemoPlan plan;
  ArmScript L{&plan.arms[0], true}, R{&plan.arms[1], false};
  // The needle's body origin is its bottom face; the pads at its mid-height.
  const double grip_x = 0.035;  // from its middle: 1.5 cm from its end
  const Vec3 rg = {grip_x, 0, 0.01}, lg = {-grip_x, 0, 0.01};
  const Vec3 hole = add(wall_p, {0, 0, 0.05});
  // The needle's middle on the hole's axis, `dx` in x from the wall's middle.
  auto needle_at = [&](double dx) { return add(hole, {dx, 0, -0.01}); };
  auto site = [&](const Vec3& needle, const Vec3& grip) {
    return add(add(needle, grip), {0, 0, kReach});
  };
  const Vec3 left_wait = site(needle_at(-0.045), add(lg, {-0.06, 0, 0.1}));
  // Taken along the needle as it lies (turned, after a disturbance), squared up once lifted.
  const Vec3 rt = turned(rg, needle_yaw);
  R.at(1.0, site(needle_p, add(rt, {0, 0, 0.08})), 1.0, needle_yaw);
  L.at(1.0, left_wait, 1.0);
  R.at(0.8, site(needle_p, rt), 1.0, needle_yaw);
  R.at(0.6, site(needle_p, rt), 0.0, needle_yaw);
  R.at(0.8, site(needle_p, add(rt, {0, 0, 0.1})), 0.0, needle_yaw);
  plan.held_from = R.t;
  plan.holds = {-1, 0};  // the right the needle (the left waits)
  // In front of the hole, 4 cm clear of the wall; from here the needle is kept on its axis.
  R.at(1.2, site(needle_at(0.09), rg), 0.0);
  const double align_from = R.t;
  R.at(0.6, site(needle_at(0.09), rg), 0.0);
  // Through: the middle 5 mm short of the wall's (its pins touch within 13 mm).
  R.at(1.4, site(needle_at(0.005), rg), 0.0);
  R.at(0.4, site(needle_at(0.005), rg), 0.0);
  const double push_end = R.t;
  // The left hand over where the end comes out while it is pushed, then down to it, close.
  L.at(R.t - 1.8 - L.t, left_wait, 1.0);
  L.at(1.4, site(needle_at(0.005), add(lg, {0, 0, 0.08})), 1.0);
  L.at(0.4, site(needle_at(0.005), add(lg, {0, 0, 0.08})), 1.0);
  L.at(0.8, site(needle_at(0.005), lg), 1.0);
  L.at(0.6, site(needle_at(0.005), lg), 0.0);
  // Hand-over: the right opens and backs off up and out; the left pulls the needle through.
  R.at(L.t - R.t, site(needle_at(0.005), rg), 0.0);
  R.at(0.6, site(needle_at(0.005), rg), 1.0);
  R.at(0.8, site(needle_at(0.005), add(rg, {0.04, 0, 0.08})), 1.0);
  L.at(0.6, site(needle_at(0.005), lg), 0.0);
  const double pull_from = L.t;
  L.at(1.4, site(needle_at(-0.07), lg), 0.0);
  L.at(0.6, site(needle_at(-0.07), lg), 0.0);
  R.at(L.t - R.t, site(needle_at(0.005), add(rg, {0.04, 0, 0.08})), 1.0);
  for (const auto& [arm, from, to] :
       {std::tuple{1, align_from, push_end}, std::tuple{0, pull_from, L.t}}) {
    Alignment a;
    a.from_t = from;
    a.to_t = to;
    a.arm = arm;
    a.moved = 0;      // the needle
    a.reference = 1;  // the wall
    a.offset = {0, 0, 0.04};
    a.mask = {false, true, true};
    plan.alignments.push_back(a);
  }
  auto& M = plan.arms[2];
  look(M, 0.0, add(needle_p, {0, 0, 0.01}), 0.35);
  look(M, 2.0, add(needle_p, {0, 0, 0.05}), 0.35);
  look(M, 2.8, hole, 0.35);
  look(M, align_from, hole, 0.3);
  look(M, push_end, add(hole, {-0.03, 0, -0.01}), 0.3);
  look(M, pull_from, add(hole, {-0.05, 0, -0.01}), 0.35);
  plan.duration = std::max(L.t, R.t);
  return plan;
}

// The demonstrators, one row a task: what plans it, and whether its hands take the objects from
// the side (level) rather than from above.
struct Demonstrator {
  std::string_view task;
  DemoPlan (*plan)(const World&);
  bool side;
};
constexpr Demonstrator kDemonstrators[] = {
    {"peg_insertion", peg_insertion, false}, {"slot_insertion", slot_insertion, false},
    {"hook_package", hook_package, true},    {"pour_test_tube", pour_test_tube, true},
    {"thread_needle", thread_needle, false},
};

const Demonstrator* find_demonstrator(std::string_view task) noexcept {
  for (const Demonstrator& d : kDemonstrators)
    if (d.task == task) return &d;
  return nullptr;
}

}  // namespace

std::array<HandState, 2> hand_states(const World& w) {
  std::array<HandState, 2> out;
  std::vector<double> q(w.joint_count());
  w.joint_positions(q);
  const char* sites[] = {"left_gripper_control", "right_gripper_control"};
  const char* hands[] = {"left", "right"};
  for (int s = 0; s < 2; ++s) {
    HandState& h = out[static_cast<std::size_t>(s)];
    if (const auto p = w.site_pose(sites[s])) {
      h.pos = p->pos;
      h.quat = p->quat;
    }
    h.gripper = q[static_cast<std::size_t>(7 * s + 6)];  // each manipulator's 7th joint
    // Held: closed and in both fingers (a finger that brushes an object knocked into it is no
    // grasp to go on with).
    for (std::size_t i = 0; i < w.object_count() && h.gripper < 0.8; ++i)
      if (w.grasped(hands[s], i)) h.holds = static_cast<int>(i);
  }
  return out;
}

DemoPlan plan_release(const World& w) {
  DemoPlan plan;
  const auto hands = hand_states(w);
  const Demonstrator* d = find_demonstrator(w.task().name);
  const bool side = d && d->side;
  std::array<double, 2> end{};
  for (int s = 0; s < 2; ++s) {
    const HandState& h = hands[static_cast<std::size_t>(s)];
    auto& out = plan.arms[static_cast<std::size_t>(s)];
    double& t = end[static_cast<std::size_t>(s)];
    // Back off up, to at least 25 cm over the table: the plan's first move then goes over the
    // objects, not through them.
    const auto up_from = [](const Vec3& p) {
      return Vec3{p[0], p[1], std::max(p[2] + 0.10, 0.25)};
    };
    if (h.holds >= 0) {
      // Down by as much as the object is above where it rests, so it is put down, not dropped.
      const auto i = static_cast<std::size_t>(h.holds);
      const double rest = w.task().objects[i].z0;
      const double dz = std::max(0.0, w.object_pose(i).pos[2] - rest);
      const auto q = side ? level() : h.quat;  // a tube rolled to pour is stood up first
      const Vec3 down = {h.pos[0], h.pos[1], h.pos[2] - dz + 0.003};
      point(out, t, 0.8, h.pos, q, h.gripper);
      point(out, t, 1.2, down, q, h.gripper);
      point(out, t, 0.6, down, q, 1.0);
      point(out, t, 0.8, up_from(down), q, 1.0);
    } else {
      point(out, t, 0.4, h.pos, h.quat, 1.0);
      point(out, t, 0.8, up_from(h.pos), h.quat, 1.0);
    }
  }
  plan.duration = std::max(end[0], end[1]);
  for (int s = 0; s < 2; ++s) {  // both hands end together
    auto& out = plan.arms[static_cast<std::size_t>(s)];
    PlanPoint last = out.back();
    last.t = plan.duration;
    out.push_back(last);
  }
  // The camera between the first two objects (what the hands go for next), from further back.
  const auto a = w.object_pose(0).pos,
             b = w.object_pose(std::min<std::size_t>(1, w.object_count() - 1)).pos;
  const Vec3 mid = {(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2 + 0.05};
  look(plan.arms[2], 0.0, mid, 0.5);
  look(plan.arms[2], plan.duration, mid, 0.5);
  return plan;
}

bool has_demonstrator(std::string_view task) noexcept {
  return find_demonstrator(task) != nullptr;
}

DemoPlan plan_demo(const World& world) {
  if (const Demonstrator* d = find_demonstrator(world.task().name)) return d->plan(world);
  throw SimError("no scripted demonstrator for task '" + std::string(world.task().name) + "'");
}

}  // namespace avaloha::sim
