// The loop's IK stage on its own: which loop arms get a chain (the robot description's names),
// pose and look-at targets solved tick by tick from the measured joints into the joints' ranges,
// the gripper passed through, and narrowed ranges kept.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "host/kin/chain.hpp"
#include "host/kin_solver.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::testing {
namespace {

using kin::ArmId;

hal::JointState state_of(const std::vector<double>& q) {
  hal::JointState s;
  s.count = static_cast<int>(q.size());
  for (std::size_t j = 0; j < q.size(); ++j)
    s.position[j] = q[j];
  s.status = hal::IoStatus::kOk;
  return s;
}

// The joints of a loop arm (a manipulator has its gripper last, after the chain's six).
std::vector<double> loop_joints(ArmId arm) {
  const kin::JointVector home = kin::home_pose(arm);
  std::vector<double> q(home.data(), home.data() + home.size());
  if (arm != ArmId::kMiddle) q.push_back(1.0);
  return q;
}

host::CartesianTarget pose_target(const kin::Pose& p, double gripper = -1) {
  host::CartesianTarget t;
  t.kind = host::CartesianTarget::Kind::kPose;
  t.position = {p.pos.x(), p.pos.y(), p.pos.z()};
  const Eigen::Quaterniond q = kin::quaternion(p);
  t.orientation = {q.w(), q.x(), q.y(), q.z()};
  t.gripper = gripper;
  return t;
}

// Solves `target` for `ticks` ticks, each from the joints the last solve commanded (a servo that
// reaches its goal), as the loop does; returns the last command.
std::vector<double> track(host::KinSolver& ik, int arm, std::vector<double> q,
                          const host::CartesianTarget& target, int ticks) {
  std::vector<double> out(q.size());
  for (int k = 0; k < ticks; ++k) {
    EXPECT_TRUE(ik.solve(arm, state_of(q), q, target, out)) << "tick " << k;
    q = out;
  }
  return q;
}

TEST(KinSolver, LoopArmsGetTheChainsTheirDescribedNamesGiveAndOthersNone) {
  auto ik = host::KinSolver::for_arm_names({"leader_left", "right", "av", "left", "nobody"});
  const std::vector<double> q = loop_joints(ArmId::kRight);
  std::vector<double> out(q.size());
  const kin::Chain right = kin::Chain::builtin(ArmId::kRight);
  const auto target = pose_target(right.fk(kin::home_pose(ArmId::kRight), right.ee_frame()));
  EXPECT_FALSE(ik.solve(0, state_of(q), q, target, out)) << "a leader has no chain";
  EXPECT_TRUE(ik.solve(1, state_of(q), q, target, out));
  EXPECT_FALSE(ik.solve(4, state_of(q), q, target, out));
  EXPECT_THROW(ik.narrow_limits(0, 3, -0.1, 0.1), std::invalid_argument);
  EXPECT_THROW(ik.narrow_limits(4, 3, -0.1, 0.1), std::invalid_argument);
  // "av" is the AV arm's alias in the description: its 7 joints.
  const std::vector<double> qm = loop_joints(ArmId::kMiddle);
  std::vector<double> outm(qm.size());
  const kin::Chain middle = kin::Chain::builtin(ArmId::kMiddle);
  EXPECT_TRUE(ik.solve(2, state_of(qm), qm,
                       pose_target(middle.fk(kin::home_pose(ArmId::kMiddle), middle.ee_frame())),
                       outm));
}

TEST(KinSolver, APoseTheArmCanReachIsReachedWithinAMillimetreInsideTheJointRanges) {
  for (const ArmId arm : {ArmId::kLeft, ArmId::kRight, ArmId::kMiddle}) {
    const kin::Chain chain = kin::Chain::builtin(arm);
    auto ik = host::KinSolver::for_arm_names({kin::arm_name(arm)});
    ik.set_manipulator_dls(true);
    // A goal 6 cm and 0.2 rad from the start: where a joint vector near home puts the hand.
    kin::JointVector goal_q = kin::home_pose(arm);
    for (int j = 0; j < chain.dof(); ++j)
      goal_q[j] += 0.12 * ((j % 2) ? 1 : -1);
    const kin::Pose goal = chain.fk(goal_q, chain.ee_frame());
    const auto q = track(ik, 0, loop_joints(arm), pose_target(goal), 150);
    kin::JointVector reached(chain.dof());
    for (int j = 0; j < chain.dof(); ++j)
      reached[j] = q[static_cast<std::size_t>(j)];
    EXPECT_TRUE(chain.within_limits(reached, 1e-9)) << kin::arm_name(arm);
    const kin::Pose at = chain.fk(reached, chain.ee_frame());
    EXPECT_LT((at.pos - goal.pos).norm(), 1e-3) << kin::arm_name(arm);
    EXPECT_LT(kin::rotation_error(goal.rot, at.rot).norm(), 1e-2) << kin::arm_name(arm);
  }
}

TEST(KinSolver, TheGripperIsPassedThroughAndKeptWhenTheTargetLeavesIt) {
  const kin::Chain chain = kin::Chain::builtin(ArmId::kLeft);
  auto ik = host::KinSolver::for_arm_names({"left"});
  const int gripper = protocol::find_arm("left")->joint_index("gripper");
  std::vector<double> q = loop_joints(ArmId::kLeft);
  const kin::Pose here = chain.fk(kin::home_pose(ArmId::kLeft), chain.ee_frame());
  std::vector<double> out(q.size());
  ASSERT_TRUE(ik.solve(0, state_of(q), q, pose_target(here, 0.3), out));
  EXPECT_DOUBLE_EQ(out[static_cast<std::size_t>(gripper)], 0.3);
  std::vector<double> last = out;
  last[static_cast<std::size_t>(gripper)] = 0.8;  // what the loop commanded last
  ASSERT_TRUE(ik.solve(0, state_of(q), last, pose_target(here, -1), out));
  EXPECT_DOUBLE_EQ(out[static_cast<std::size_t>(gripper)], 0.8);
}

TEST(KinSolver, ANarrowedForearmRollStaysInItsRangeWhateverThePoseAsks) {
  const kin::Chain chain = kin::Chain::builtin(ArmId::kLeft);
  auto ik = host::KinSolver::for_arm_names({"left"});
  ik.set_manipulator_dls(true);
  const int roll = protocol::find_arm("left")->joint_index("forearm_roll");
  ik.narrow_limits(0, roll, -0.1, 0.1);
  EXPECT_THROW(ik.narrow_limits(0, roll, 0.2, 0.1), std::invalid_argument);
  kin::JointVector goal_q = kin::home_pose(ArmId::kLeft);
  goal_q[roll] = 0.9;  // a pose reached most easily by rolling the forearm far
  const auto q =
      track(ik, 0, loop_joints(ArmId::kLeft), pose_target(chain.fk(goal_q, chain.ee_frame())), 150);
  EXPECT_LE(std::abs(q[static_cast<std::size_t>(roll)]), 0.1 + 1e-9);
}

TEST(KinSolver, TheAvArmLooksAtAPointFromTheAskedDistance) {
  const kin::Chain chain = kin::Chain::builtin(ArmId::kMiddle);
  auto ik = host::KinSolver::for_arm_names({"middle"});
  const kin::Pose start = chain.fk(kin::home_pose(ArmId::kMiddle), chain.ee_frame());
  host::CartesianTarget t;
  t.kind = host::CartesianTarget::Kind::kLookAt;
  const Eigen::Vector3d point =
      start.pos + start.rot.col(0) * 0.35 + Eigen::Vector3d(0.05, 0, -0.05);
  t.point = {point.x(), point.y(), point.z()};
  t.distance = 0.3;
  const auto q = track(ik, 0, loop_joints(ArmId::kMiddle), t, 200);
  kin::JointVector reached(chain.dof());
  for (int j = 0; j < chain.dof(); ++j)
    reached[j] = q[static_cast<std::size_t>(j)];
  const kin::Pose cam = chain.fk(reached, chain.ee_frame());
  const Eigen::Vector3d to_point = point - cam.pos;
  // The camera's optical axis is its frame's x (the ZED centre frame looks along +x).
  EXPECT_LT(std::acos(std::clamp(to_point.normalized().dot(cam.rot.col(0)), -1.0, 1.0)), 0.02);
  EXPECT_NEAR(to_point.norm(), 0.3, 0.01);
}

}  // namespace
}  // namespace avaloha::testing
