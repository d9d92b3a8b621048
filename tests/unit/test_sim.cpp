// The MuJoCo model, the tasks' stage rules, the world API and the offscreen renderer.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <array>
#include <cmath>
#include <cstring>
#include <set>
#include <utility>

#include "sim/renderer.hpp"
#include "sim/world.hpp"

namespace avaloha::sim {
namespace {

std::array<double, 3> site_pos(const World& w, const char* site) {
  const int id = mj_name2id(w.model(), mjOBJ_SITE, site);
  EXPECT_GE(id, 0) << site;
  const double* p = w.data()->site_xpos + 3 * id;
  return {p[0], p[1], p[2]};
}

void expect_near(const std::array<double, 3>& got, const std::array<double, 3>& want, double tol,
                 const std::string& what) {
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(got[i], want[i], tol) << what << " axis " << i;
}

std::vector<double> home_pose(bool av = true) {
  std::vector<double> q;
  for (int side = 0; side < 2; ++side) {
    q.insert(q.end(), kArmHome.begin(), kArmHome.end());
    q.push_back(1.0);
  }
  if (av) q.insert(q.end(), kAvHome.begin(), kAvHome.end());
  return q;
}

TEST(Model, LoadsInBothVariantsForEveryTask) {
  for (const auto& t : all_tasks()) {
    World three(t.name);
    EXPECT_EQ(three.joint_count(), 21u);
    EXPECT_EQ(three.model()->nu, 21) << t.name;
    EXPECT_EQ(three.camera_names().size(), 6u);
    EXPECT_EQ(three.model()->nq, 23 + 7 * static_cast<int>(t.objects.size())) << t.name;
    WorldOptions o;
    o.av_arm = false;
    World two(t.name, o);
    EXPECT_EQ(two.joint_count(), 14u);
    EXPECT_EQ(two.model()->nu, 14);
    EXPECT_EQ(two.model()->nq, 16 + 7 * static_cast<int>(t.objects.size()));
    EXPECT_LT(mj_name2id(two.model(), mjOBJ_CAMERA, "zed_cam_left"), 0);
    EXPECT_NEAR(three.control_period(), 0.04, 1e-12);
  }
}

// Forward kinematics against the chain numbers of avaloha_facts.md 1.9.
TEST(Model, ForwardKinematicsMatchesTheFacts) {
  World w("peg_insertion");
  std::vector<double> zero(21, 0.0);
  w.set_joint_positions(zero);
  expect_near(site_pos(w, "left_gripper_control"), {-0.0397, 0.0320, 0.4471}, 5e-4, "q=0 left");
  expect_near(site_pos(w, "middle_zed_camera_center"), {0.0002, -0.0410, 0.5150}, 5e-4, "q=0 zed");
  w.set_joint_positions(home_pose());
  expect_near(site_pos(w, "left_gripper_control"), {-0.1969, 0.0320, 0.2004}, 5e-4, "home left");
  expect_near(site_pos(w, "right_gripper_control"), {0.1969, 0.0320, 0.2004}, 5e-4, "home right");
  expect_near(site_pos(w, "left_gripper"), {-0.0670, 0.0320, 0.1941}, 5e-4, "home fingertip");
  expect_near(site_pos(w, "middle_zed_camera_center"), {0.0002, -0.2554, 0.4045}, 5e-4, "AV pose");
  const int wl = mj_name2id(w.model(), mjOBJ_CAMERA, "wrist_cam_left");
  const double* wp = w.data()->cam_xpos + 3 * wl;
  expect_near({wp[0], wp[1], wp[2]}, {-0.1695, 0.0319, 0.2822}, 5e-4, "wrist cam");
  // Cameras look along their -z axis: the wrist camera 26 degrees below the gripper axis.
  const double* wm = w.data()->cam_xmat + 9 * wl;
  expect_near({-wm[2], -wm[5], -wm[8]}, {0.896, 0, -0.444}, 5e-3, "wrist cam view");
  for (const char* zed : {"zed_cam_left", "zed_cam_right"}) {
    const int id = mj_name2id(w.model(), mjOBJ_CAMERA, zed);
    const double* p = w.data()->cam_xpos + 3 * id;
    const double x = std::string(zed) == "zed_cam_left" ? -0.0298 : 0.0302;
    expect_near({p[0], p[1], p[2]}, {x, -0.2554, 0.4045}, 5e-4, zed);
    const double* m = w.data()->cam_xmat + 9 * id;
    EXPECT_NEAR(m[0], 1.0, 1e-3) << zed << ": image x-axis along +x world";
    EXPECT_NEAR(-m[8], -std::sin(28.6 * 3.14159265358979 / 180), 5e-3)
        << zed << ": pitched 28.6 deg down";
  }
  const int oh = mj_name2id(w.model(), mjOBJ_CAMERA, "overhead_cam");
  const double* om = w.data()->cam_xmat + 9 * oh;
  expect_near({-om[2], -om[5], -om[8]}, {0, 0.4223, -0.9064}, 1e-3, "overhead view");
}

// ---- stage rules on their own, with hand-written contact sets.
class FakeContacts : public ContactQuery {
 public:
  FakeContacts(const TaskInfo& t,
               std::initializer_list<std::pair<const char*, const char*>> pairs) {
    for (auto [a, b] : pairs)
      set_.insert({index(t, a), index(t, b)});
  }
  bool touching(int a, int b) const override { return set_.count({a, b}) || set_.count({b, a}); }

 private:
  static int index(const TaskInfo& t, std::string_view n) {
    for (std::size_t i = 0; i < t.groups.size(); ++i) {
      if (t.groups[i].name == n) return static_cast<int>(i);
    }
    ADD_FAILURE() << "no group " << n;
    return -1;
  }
  std::set<std::pair<int, int>> set_;
};

int stage_of(const char* task, std::initializer_list<std::pair<const char*, const char*>> c,
             StageLatch latch = {}) {
  const auto& t = *find_task(task);
  return t.stage(FakeContacts(t, c), latch);
}

TEST(StageRules, PegInsertion) {
  EXPECT_EQ(stage_of("peg_insertion", {}), 0);
  EXPECT_EQ(stage_of("peg_insertion", {{"left", "hole"}, {"right", "peg"}, {"peg", "table"}}), 1);
  EXPECT_EQ(stage_of("peg_insertion", {{"left", "hole"}, {"right", "peg"}}), 2);
  EXPECT_EQ(stage_of("peg_insertion", {{"peg", "hole"}}), 3);
  EXPECT_EQ(stage_of("peg_insertion", {{"peg", "hole"}, {"hole", "table"}}), 0);
  EXPECT_EQ(stage_of("peg_insertion", {{"peg", "pin"}, {"peg", "table"}}), 4);
}

TEST(StageRules, SlotInsertion) {
  EXPECT_EQ(stage_of("slot_insertion", {{"stick", "table"}, {"left", "stick"}}), 0);
  EXPECT_EQ(stage_of("slot_insertion", {{"left", "stick"}, {"right", "stick"}, {"stick", "table"}}),
            1);
  EXPECT_EQ(stage_of("slot_insertion", {{"left", "stick"}, {"right", "stick"}}), 2);
  EXPECT_EQ(stage_of("slot_insertion", {{"stick", "slot"}}), 3);
  EXPECT_EQ(stage_of("slot_insertion", {{"pin-stick", "pin-slot"}}), 4);
}

TEST(StageRules, HookPackage) {
  EXPECT_EQ(stage_of("hook_package", {{"package", "table"}}), 0);
  EXPECT_EQ(
      stage_of("hook_package", {{"left", "package"}, {"right", "package"}, {"package", "table"}}),
      1);
  EXPECT_EQ(stage_of("hook_package", {{"left", "package"}, {"right", "package"}}), 2);
  EXPECT_EQ(stage_of("hook_package", {{"hook", "package"}}), 3);
  EXPECT_EQ(stage_of("hook_package", {{"pin-package", "pin-hook"}}), 4);
}

TEST(StageRules, PourTestTube) {
  EXPECT_EQ(stage_of("pour_test_tube", {{"ball", "tube1"}, {"tube1", "table"}}), 0);
  EXPECT_EQ(stage_of("pour_test_tube", {{"right", "tube1"}, {"left", "tube2"}, {"tube2", "table"}}),
            1);
  EXPECT_EQ(stage_of("pour_test_tube", {{"right", "tube1"}, {"left", "tube2"}}), 2);
  EXPECT_EQ(stage_of("pour_test_tube", {{"ball", "pin"}}), 3);
}

TEST(StageRules, ThreadNeedleLatchesThreaded) {
  EXPECT_EQ(stage_of("thread_needle", {{"right", "needle"}, {"needle", "table"}}), 1);
  EXPECT_EQ(stage_of("thread_needle", {{"right", "needle"}}), 2);
  EXPECT_EQ(stage_of("thread_needle", {{"needle", "wall"}}), 3);
  StageLatch latch;
  const auto& t = *find_task("thread_needle");
  EXPECT_EQ(t.stage(FakeContacts(t, {{"pin-needle", "pin-wall"}, {"right", "needle"}}), latch), 4);
  EXPECT_TRUE(latch.threaded);
  // Handed over: left holds, right let go, needle out of the hole and off the table.
  EXPECT_EQ(t.stage(FakeContacts(t, {{"left", "needle"}}), latch), 5);
  EXPECT_EQ(t.stage(FakeContacts(t, {{"left", "needle"}, {"right", "needle"}}), latch), 4);
  EXPECT_EQ(stage_of("thread_needle", {{"left", "needle"}}), 0);  // not threaded yet
}

// ---- the same rules on hand-placed physical states.
Pose at(double x, double y, double z) {
  return Pose{{x, y, z}, {1, 0, 0, 0}};
}

std::array<double, 3> pad_between(const World& w, const char* side) {
  // Midway between the two pads of one gripper, where a grasped object sits.
  const std::string s(side);
  const int a = mj_name2id(w.model(), mjOBJ_GEOM, (s + "_left_finger_g0").c_str());
  const int b = mj_name2id(w.model(), mjOBJ_GEOM, (s + "_right_finger_g0").c_str());
  const double* pa = w.data()->geom_xpos + 3 * a;
  const double* pb = w.data()->geom_xpos + 3 * b;
  return {(pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2, (pa[2] + pb[2]) / 2};
}

TEST(HandPlaced, StartStatesAreStageZero) {
  for (const auto& t : all_tasks()) {
    World w(t.name);
    for (std::uint64_t seed : {0, 1, 2, 7}) {
      w.reset(seed);
      EXPECT_EQ(w.stage(), 0) << t.name << " seed " << seed;
      const auto hold = home_pose();
      for (int k = 0; k < 10; ++k) {
        ASSERT_EQ(w.set_controls(hold), StepStatus::kOk);
        ASSERT_EQ(w.step(), StepStatus::kOk) << w.last_error();
      }
      EXPECT_EQ(w.stage(), 0) << t.name << " seed " << seed << " after 10 steps";
    }
  }
}

TEST(HandPlaced, PegInsertionStages) {
  World w("peg_insertion");
  auto q = home_pose();
  q[6] = q[13] = 0.0;  // close on the objects
  w.set_joint_positions(q);
  const auto l = pad_between(w, "left"), r = pad_between(w, "right");
  // The socket held by its -y plate (hole-4, 2 cm off its axis), the peg by its middle.
  // Both held 3 cm off centre, outward, so the 12 cm objects do not meet between the grippers.
  const std::array<double, 3> hole = {l[0] - 0.03, l[1] + 0.02, l[2]};
  w.set_object_pose(1, at(hole[0], hole[1], hole[2]));
  w.set_object_pose(0, at(r[0] + 0.03, r[1], r[2]));
  EXPECT_EQ(w.refresh_stage(), 2);
  // The peg against the socket's +y wall at its mouth, short of the pin.
  w.set_object_pose(0, at(hole[0] + 0.105, hole[1] + 0.0085, hole[2]));
  EXPECT_EQ(w.refresh_stage(), 3);
  w.set_object_pose(0, at(hole[0], hole[1], hole[2]));  // on the pin, 2 cm in
  EXPECT_EQ(w.refresh_stage(), 4);
}

TEST(HandPlaced, SlotHookTubeNeedleFinalStages) {
  {
    World w("slot_insertion");
    w.set_object_pose(0, at(0, 0.12, 0));
    w.set_object_pose(1, at(0, 0.12, 0.001));  // stick lowered into the channel
    EXPECT_EQ(w.refresh_stage(), 4);
  }
  {
    World w("hook_package");
    const auto hook = w.object_pose(0).pos;
    // The hook's pin runs along (0, -0.964, 0.268) from the hook origin: hang the handle's pin
    // 5 cm out along it.
    const std::array<double, 3> on_hook = {hook[0], hook[1] - 0.05 * 0.964, hook[2] + 0.05 * 0.268};
    w.set_object_pose(1, at(on_hook[0], on_hook[1] + 0.01, on_hook[2] - 0.11));
    EXPECT_EQ(w.refresh_stage(), 4);
  }
  {
    World w("pour_test_tube");
    const auto tube2 = w.object_pose(2).pos;
    w.set_object_pose(1, at(tube2[0], tube2[1], tube2[2] + 0.0));  // the ball inside tube2
    EXPECT_EQ(w.refresh_stage(), 3);
  }
  {
    World w("thread_needle");
    auto q = home_pose();
    q[6] = q[13] = 0.0;
    w.set_joint_positions(q);
    const auto wall = w.object_pose(1).pos;
    const auto r = pad_between(w, "right");
    w.set_object_pose(0, at(r[0], r[1], r[2]));
    EXPECT_EQ(w.refresh_stage(), 2);
    w.set_object_pose(0, at(wall[0], wall[1], wall[2] + 0.04));  // through the hole
    EXPECT_EQ(w.refresh_stage(), 4);
    const auto l = pad_between(w, "left");
    w.set_object_pose(0, at(l[0], l[1], l[2]));  // handed to the left gripper
    EXPECT_EQ(w.refresh_stage(), 5);
  }
}

TEST(Starts, StayInsideTheirRanges) {
  for (const auto& t : all_tasks()) {
    World w(t.name);
    for (std::uint64_t seed = 0; seed < 30; ++seed) {
      w.reset(seed);
      for (std::size_t i = 0; i < t.objects.size(); ++i) {
        const auto& o = t.objects[i];
        const auto p = w.object_pose(i).pos;
        const auto& src = o.same_as >= 0 ? t.objects[static_cast<std::size_t>(o.same_as)] : o;
        EXPECT_GE(p[0], src.x0 - 1e-12) << t.name << " " << o.body;
        EXPECT_LE(p[0], src.x1 + 1e-12) << t.name << " " << o.body;
        EXPECT_GE(p[1], src.y0 - 1e-12) << t.name << " " << o.body;
        EXPECT_LE(p[1], src.y1 + 1e-12) << t.name << " " << o.body;
        EXPECT_GE(p[2], src.z0 - 1e-12);
        EXPECT_LE(p[2], src.z1 + 1e-12);
      }
    }
    // Different seeds give different starts.
    w.reset(1);
    const auto a = w.object_pose(0).pos;
    w.reset(2);
    EXPECT_NE(a, w.object_pose(0).pos) << t.name;
  }
}

std::vector<double> run(World& w, std::uint64_t seed, int steps) {
  w.reset(seed);
  auto q = home_pose();
  for (int k = 0; k < steps; ++k) {
    q[0] = 0.3 * std::sin(0.05 * k);
    q[8] = -0.4 * std::sin(0.03 * k);
    q[6] = 0.5 + 0.5 * std::cos(0.1 * k);
    q[14] = 0.2 * std::sin(0.07 * k);
    EXPECT_EQ(w.set_controls(q), StepStatus::kOk);
    EXPECT_EQ(w.step(), StepStatus::kOk) << w.last_error();
  }
  std::vector<double> s(w.data()->qpos, w.data()->qpos + w.model()->nq);
  s.insert(s.end(), w.data()->qvel, w.data()->qvel + w.model()->nv);
  return s;
}

TEST(Determinism, SameSeedAndControlsAreBitIdenticalAfter500Steps) {
  World a("thread_needle"), b("thread_needle");
  const auto sa = run(a, 11, 500);
  const auto sb = run(b, 11, 500);
  ASSERT_EQ(sa.size(), sb.size());
  EXPECT_EQ(std::memcmp(sa.data(), sb.data(), sa.size() * sizeof(double)), 0);
  const auto sc = run(b, 12, 500);
  EXPECT_NE(std::memcmp(sa.data(), sc.data(), sa.size() * sizeof(double)), 0);
}

TEST(Snapshot, RestoreThenStepReproducesBitForBit) {
  World w("pour_test_tube");
  run(w, 3, 50);
  const auto snap = w.snapshot();
  auto q = home_pose();
  auto go = [&] {
    for (int k = 0; k < 50; ++k) {
      q[1] = -0.2 + 0.002 * k;
      w.set_controls(q);
      w.step();
    }
    return std::vector<double>(w.data()->qpos, w.data()->qpos + w.model()->nq);
  };
  const auto first = go();
  w.restore(snap);
  EXPECT_EQ(w.step_count(), 50);
  const auto second = go();
  EXPECT_EQ(std::memcmp(first.data(), second.data(), first.size() * sizeof(double)), 0);
  World other("peg_insertion");
  EXPECT_THROW(other.restore(snap), SimError);
}

TEST(BadInput, ClearErrors) {
  try {
    World w("make_coffee");
    FAIL();
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown task 'make_coffee'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("thread_needle"), std::string::npos);
  }
  WorldOptions o;
  o.model_dir = "/nonexistent/models";
  try {
    World w("peg_insertion", o);
    FAIL();
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/models/scene.xml"), std::string::npos);
  }
  World w("peg_insertion");
  std::vector<double> short_q(20, 0.0);
  EXPECT_EQ(w.set_controls(short_q), StepStatus::kBadControlLength);
  EXPECT_NE(w.last_error().find("expected 21"), std::string::npos);
  auto q = home_pose();
  q[3] = std::nan("");
  EXPECT_EQ(w.set_controls(q), StepStatus::kNonFiniteControl);
  EXPECT_NE(w.last_error().find("left_forearm_roll"), std::string::npos);
  EXPECT_EQ(w.step(), StepStatus::kOk);  // the previous targets stayed
}

TEST(BadInput, DivergenceIsAnErrorWithTheStepNumber) {
  World w("peg_insertion");
  w.step();
  // Blow the state up the way an unstable model would.
  const_cast<mjData*>(w.data())->qvel[0] = 1e30;
  EXPECT_EQ(w.step(), StepStatus::kDiverged);
  EXPECT_NE(w.last_error().find("control step 1"), std::string::npos) << w.last_error();
  EXPECT_EQ(w.step(), StepStatus::kFaulted);
  w.reset(0);
  EXPECT_EQ(w.step(), StepStatus::kOk);
}

double mean_abs_diff(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    s += std::abs(int{a[i]} - int{b[i]});
  return s / static_cast<double>(a.size());
}

double spread(const std::vector<std::uint8_t>& a) {
  double m = 0, v = 0;
  for (auto x : a)
    m += x;
  m /= static_cast<double>(a.size());
  for (auto x : a)
    v += (x - m) * (x - m);
  return std::sqrt(v / static_cast<double>(a.size()));
}

TEST(Render, EveryCameraSeesASceneAndTheStereoPairDiffers) {
  World w("peg_insertion");
  Renderer r(w.model(), 80, 64);
  std::vector<std::vector<std::uint8_t>> frames;
  for (const auto& cam : w.camera_names()) {
    frames.emplace_back(r.frame_bytes());
    r.render(w.data(), cam, frames.back());
    EXPECT_GT(spread(frames.back()), 10.0) << cam << " looks blank";
  }
  const double stereo = mean_abs_diff(frames[4], frames[5]);
  EXPECT_GT(stereo, 1.0) << "the two eyes must see different images";
  EXPECT_LT(stereo, 60.0) << "but of the same scene";
  EXPECT_THROW(r.render(w.data(), "no_such_cam", frames[0]), SimError);
  EXPECT_THROW(Renderer(w.model(), 4000, 64), SimError);
}

TEST(Render, RenderingDoesNotTouchThePhysics) {
  World w("hook_package");
  const std::vector<double> before(w.data()->qpos, w.data()->qpos + w.model()->nq);
  Renderer r(w.model(), 64, 48);
  std::vector<std::uint8_t> rgb(r.frame_bytes());
  for (const auto& cam : w.camera_names())
    r.render(w.data(), cam, rgb);
  EXPECT_EQ(std::memcmp(before.data(), w.data()->qpos, before.size() * sizeof(double)), 0);
}

}  // namespace
}  // namespace avaloha::sim

namespace avaloha::sim {
namespace {

// The ball's centre is 4 cm from its body's origin: spinning, the two move apart, and a planner
// that follows the ball needs the centre's velocity. Checked against the free joint's own
// velocities (linear at the origin in the world frame, angular in the body's).
TEST(ObjectPointVelocity, IsTheVelocityOfThatPointOfASpinningBodyNotOfItsOrigin) {
  World w("pour_test_tube");
  w.reset(3);
  Snapshot s = w.snapshot();
  const int j = mj_name2id(w.model(), mjOBJ_JOINT, "ball_joint");
  ASSERT_GE(j, 0);
  const int dof = w.model()->jnt_dofadr[j];
  const double v[3] = {0.02, -0.01, 0.005}, spin_local[3] = {3.0, -2.0, 5.0};
  for (int k = 0; k < 3; ++k) {
    s.qvel[static_cast<std::size_t>(dof + k)] = v[k];
    s.qvel[static_cast<std::size_t>(dof + 3 + k)] = spin_local[k];
  }
  w.restore(s);
  const std::array<double, 3> centre = {0, 0, 0.04};
  const Pose p = w.object_pose(1);
  double spin[3], arm[3], cross[3];
  mju_rotVecQuat(spin, spin_local, p.quat.data());
  mju_rotVecQuat(arm, centre.data(), p.quat.data());
  mju_cross(cross, spin, arm);
  const auto got = w.object_point_velocity(1, centre);
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(got[k], v[k] + cross[k], 1e-9) << "axis " << k;
  // The origin moves as the joint says; the centre, 4 cm out, 0.2 m/s faster here.
  const auto origin = w.object_point_velocity(1, {0, 0, 0});
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(origin[k], v[k], 1e-9) << "axis " << k;
  EXPECT_GT(std::hypot(got[0] - origin[0], got[1] - origin[1], got[2] - origin[2]), 0.1);
}

// The demonstrator keeps a hand's fingers just clear of the table by this point, so it must
// agree with MuJoCo's own collision detection: lowered a little at a time, the right hand's
// fingers touch the table just when their lowest point reaches it, not before.
TEST(LowestFingerPoint, ReachesTheTableJustWhenTheFingersTouchIt) {
  World w("pour_test_tube");
  const int table = mj_name2id(w.model(), mjOBJ_GEOM, "table");
  const int links[2] = {mj_name2id(w.model(), mjOBJ_BODY, "right_left_finger_link"),
                        mj_name2id(w.model(), mjOBJ_BODY, "right_right_finger_link")};
  ASSERT_GE(table, 0);
  auto fingers_on_table = [&] {
    const mjData* d = w.data();
    for (int c = 0; c < d->ncon; ++c) {
      const int g1 = d->contact[c].geom1, g2 = d->contact[c].geom2;
      const int other = g1 == table ? g2 : g2 == table ? g1 : -1;
      if (other < 0) continue;
      const int b = w.model()->geom_bodyid[other];
      if (b == links[0] || b == links[1]) return true;
    }
    return false;
  };
  auto q = home_pose();
  w.set_joint_positions(q);
  const auto start = w.lowest_finger_point("right");
  ASSERT_TRUE(start.has_value());
  ASSERT_GT((*start)[2], 0.02) << "home: the fingers well over the table";
  EXPECT_FALSE(w.lowest_finger_point("middle").has_value());
  // The right shoulder (loop joint 8) the way that lowers the hand.
  q[8] += 0.01;
  w.set_joint_positions(q);
  const double way = w.lowest_finger_point("right").value()[2] < (*start)[2] ? 1.0 : -1.0;
  q[8] -= 0.01;
  bool touched = false;
  int steps = 0;
  for (; steps < 2000 && !touched; ++steps) {
    q[8] += way * 0.0005;
    w.set_joint_positions(q);
    const double z = w.lowest_finger_point("right").value()[2];
    touched = fingers_on_table();
    if (z > 0.002) {
      ASSERT_FALSE(touched) << "the fingers touch the table with their lowest point " << z
                            << " m over it";
    }
    if (touched) {
      EXPECT_LT(z, 0.002) << "touching, the lowest point is " << z << " m over the table";
      EXPECT_GT(z, -0.003) << "only just touching, yet " << -z << " m into it";
    }
  }
  EXPECT_TRUE(touched) << "lowered for " << steps << " steps, the fingers never met the table";
}

TEST(MujocoErrors, AreReportedAndExitInsteadOfWaitingForEnter) {
  install_mujoco_handlers();
  EXPECT_EXIT(mju_error("boom"), ::testing::ExitedWithCode(3), "MuJoCo error: boom");
}

}  // namespace
}  // namespace avaloha::sim
