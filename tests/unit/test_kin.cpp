// The IK solvers' promises: reach, limits, speed, bad input, no allocation, look-at.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "host/kin/query.hpp"
#include "support/count_allocations.hpp"
#include "support/random_joints.hpp"

namespace avaloha::kin {
namespace {

constexpr ArmId kArms[] = {ArmId::kLeft, ArmId::kRight, ArmId::kMiddle};

using testing::random_q;

JointVector rest(const Chain& c) {
  return home_pose(*parse_arm(c.name()));
}

TEST(Chain, FramesAnswerToShortNames) {
  const Chain left = Chain::builtin(ArmId::kLeft);
  EXPECT_EQ(left.frame_index("gripper"), left.frame_index("left_gripper"));
  EXPECT_GE(left.frame_index("wrist_cam_left"), 0);
  EXPECT_EQ(left.frame_index("zed_cam_left"), -1);
  EXPECT_EQ(left.frame_name(left.ee_frame()), "left_gripper_control");
  const Chain middle = Chain::builtin(ArmId::kMiddle);
  EXPECT_EQ(middle.frame_name(middle.ee_frame()), "middle_zed_camera_center");
  EXPECT_EQ(middle.dof(), 7);
}

TEST(Chain, RejectsABrokenSpecByName) {
  ChainSpec spec = builtin_chain_spec(ArmId::kLeft);
  spec.joints[2].axis = {0, 2, 0};
  try {
    Chain c(spec);
    FAIL() << "accepted a non-unit axis";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("left_elbow"), std::string::npos) << e.what();
  }
  spec = builtin_chain_spec(ArmId::kLeft);
  spec.dof = 9;
  EXPECT_THROW(Chain{spec}, std::invalid_argument);
}

TEST(IkQuery, APoseTargetIsReachedAndALookAtTargetWatchesItsPoint) {
  const auto c = kin::Chain::builtin(kin::ArmId::kMiddle);
  kin::IkQuery q;
  const auto rest = kin::home_pose(kin::ArmId::kMiddle);
  q.position = c.fk(rest, c.ee_frame()).pos + Eigen::Vector3d(0.03, -0.02, 0.02);
  const auto a = kin::solve_query(c, q);
  EXPECT_EQ(a.solver, "dls");
  EXPECT_TRUE(a.status.converged()) << kin::ik_outcome_name(a.status.outcome);
  EXPECT_LT((a.reached.pos - *q.position).norm(), 1e-3);
  kin::IkQuery look;
  look.look_at = Eigen::Vector3d(0.0, 0.0, 0.0);
  look.distance = 0.4;
  const auto b = kin::solve_query(c, look);
  ASSERT_TRUE(b.status.converged());
  const Eigen::Vector3d forward = b.reached.rot.col(0);  // the site looks along its x
  const Eigen::Vector3d to_point = (Eigen::Vector3d::Zero() - b.reached.pos).normalized();
  EXPECT_GT(forward.dot(to_point), 0.999);
  EXPECT_NEAR((b.reached.pos - Eigen::Vector3d::Zero()).norm(), 0.4, 1e-3);
}

TEST(IkQuery, EveryMistakeNamesItsFlag) {
  const auto c = kin::Chain::builtin(kin::ArmId::kMiddle);
  auto message = [&](const kin::IkQuery& q) {
    try {
      kin::solve_query(c, q);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  kin::IkQuery q;
  EXPECT_NE(message(q).find("give a target"), std::string::npos);
  q.position = Eigen::Vector3d(0, 0, 0.3);
  q.solver = "grad";
  EXPECT_NE(message(q).find("--solver grad"), std::string::npos);
  q.solver = "auto";
  q.frame = "nose";
  EXPECT_NE(message(q).find("--frame nose"), std::string::npos);
  q.frame.clear();
  q.look_at = Eigen::Vector3d(0, 0, 0);
  EXPECT_NE(message(q).find("--look-at replaces"), std::string::npos);
  EXPECT_THROW(kin::joint_vector(c, {0, 0, 0}, false, "--q"), std::invalid_argument);
  std::vector<double> far(static_cast<std::size_t>(c.dof()), 0.0);
  far[0] = 100;
  try {
    kin::joint_vector(c, far, false, "--q");
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("outside its range"), std::string::npos);
  }
  EXPECT_THROW(kin::rotation_from_quaternion(0, 0, 0, 0), std::invalid_argument);
}

TEST(RotationError, IsAxisTimesAngleEvenAtPi) {
  for (double angle : {1e-9, 0.3, 2.0, M_PI - 1e-9, M_PI}) {
    const Eigen::Vector3d axis = Eigen::Vector3d(1, -2, 0.5).normalized();
    const Eigen::Matrix3d cur = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const Eigen::Matrix3d tgt = Eigen::AngleAxisd(angle, axis).toRotationMatrix() * cur;
    const Eigen::Vector3d e = rotation_error(tgt, cur);
    EXPECT_NEAR(e.norm(), angle, 1e-8);
    if (angle < M_PI - 1e-6) {
      EXPECT_LT((e - angle * axis).norm(), 1e-8);
    }
  }
}

// A target `span` rad (per joint) away from the start in joint space: what teleoperation asks of a
// warm-started solver when the operator moves fast.
JointVector near(const Chain& c, const JointVector& from, double span, std::mt19937_64& rng) {
  JointVector q(c.dof());
  for (int j = 0; j < c.dof(); ++j) {
    std::uniform_real_distribution<double> u(std::max(c.lower()[j], from[j] - span),
                                             std::min(c.upper()[j], from[j] + span));
    q[j] = u(rng);
  }
  return q;
}

DlsParams dls_params(const Chain& c) {
  DlsParams p;
  if (c.dof() == 6) p.k_null.fill(0);  // no self-motion to pull along
  return p;
}

bool reached(const IkStatus& st) {
  return st.pos_residual < 1e-3 && st.rot_residual < 0.01;
}

// One iteration per call, so the joint range and the speed limit are checked after every iteration.
// The AV arm tracks with this solver; the manipulators track with GradIk (tests below) and get
// DLS only for targets anywhere (with restarts), since a 6-joint arm held by a limit has no
// self-motion to go round it (98-99 % here from random starts).
TEST(DlsIk, TracksNinetyNinePercentOfTargetsWithinLimitsAndSpeedEveryIteration) {
  std::mt19937_64 rng(7);
  for (ArmId arm : {ArmId::kMiddle}) {
    const Chain chain = Chain::builtin(arm);
    const DlsIk ik(chain, dls_params(chain));
    const double max_step = ik.params().max_joint_velocity * ik.params().dt + 1e-12;
    int ok = 0;
    constexpr int kTrials = 1000;
    for (int t = 0; t < kTrials; ++t) {
      JointVector q = random_q(chain, rng);
      const Pose target = chain.fk(near(chain, q, 0.5, rng), chain.ee_frame());
      JointVector out(chain.dof());
      IkStatus st;
      for (int it = 0; it < 300; ++it) {
        st = ik.solve(target, q, out, 1);
        ASSERT_TRUE(chain.within_limits(out))
            << arm_name(arm) << " trial " << t << " iteration " << it;
        ASSERT_LE((out - q).cwiseAbs().maxCoeff(), max_step) << arm_name(arm) << " trial " << t;
        q = out;
        if (st.converged()) break;
      }
      ok += reached(st);
    }
    std::printf("[ DLS %s ] tracking: %d of %d targets within 1 mm / 0.01 rad\n", arm_name(arm), ok,
                kTrials);
    EXPECT_GE(ok, kTrials * 99 / 100) << arm_name(arm);
  }
}

TEST(DlsIk, ReachesNinetyNinePercentOfTargetsAnywhereWithSeededRestarts) {
  std::mt19937_64 rng(8), seeds(9);
  for (ArmId arm : kArms) {
    const Chain chain = Chain::builtin(arm);
    const DlsIk ik(chain, dls_params(chain));
    int ok = 0;
    constexpr int kTrials = 1000;
    for (int t = 0; t < kTrials; ++t) {
      const Pose target = chain.fk(random_q(chain, rng), chain.ee_frame());
      JointVector out(chain.dof());
      const IkStatus st = solve_restarts(ik, target, rest(chain), out, 30, 40, seeds);
      ASSERT_TRUE(chain.within_limits(out));
      ok += reached(st);
    }
    std::printf("[ DLS %s ] anywhere: %d of %d targets within 1 mm / 0.01 rad\n", arm_name(arm), ok,
                kTrials);
    EXPECT_GE(ok, kTrials * 99 / 100) << arm_name(arm);
  }
}

TEST(DlsIk, SameSeedSameAnswerBitForBit) {
  const Chain chain = Chain::builtin(ArmId::kMiddle);
  const DlsIk ik(chain);
  std::mt19937_64 rng(3);
  const Pose target = chain.fk(random_q(chain, rng), chain.ee_frame());
  JointVector a(7), b(7);
  std::mt19937_64 s1(42), s2(42);
  solve_restarts(ik, target, rest(chain), a, 30, 5, s1);
  solve_restarts(ik, target, rest(chain), b, 30, 5, s2);
  for (int j = 0; j < 7; ++j)
    EXPECT_EQ(a[j], b[j]);
}

TEST(GradIk, TracksNinetyNinePercentOfTargetsNearTheWorkingPoseWithinLimits) {
  std::mt19937_64 rng(10);
  for (ArmId arm : {ArmId::kLeft, ArmId::kRight}) {
    const Chain chain = Chain::builtin(arm);
    const GradIk ik(chain);
    int ok = 0;
    constexpr int kTrials = 500;
    for (int t = 0; t < kTrials; ++t) {
      JointVector q = rest(chain);
      const Pose target = chain.fk(near(chain, q, 0.5, rng), chain.ee_frame());
      JointVector out(6);
      IkStatus st;
      for (int tick = 0; tick < 200; ++tick) {
        st = ik.solve(target, q, out);
        ASSERT_TRUE(chain.within_limits(out))
            << arm_name(arm) << " trial " << t << " tick " << tick;
        q = out;
        if (st.converged()) break;
      }
      ok += reached(st);
    }
    std::printf("[ GradIK %s ] %d of %d targets within 1 mm / 0.01 rad\n", arm_name(arm), ok,
                kTrials);
    EXPECT_GE(ok, kTrials * 99 / 100) << arm_name(arm);
  }
}

// The descent uses the analytic gradient in place of the paper's central differences.
TEST(GradIk, CostGradientIsTheCentralDifference) {
  std::mt19937_64 rng(12);
  const Chain chain = Chain::builtin(ArmId::kRight);
  const GradIk ik(chain);
  for (int t = 0; t < 50; ++t) {
    const JointVector q0 = random_q(chain, rng, 0.1);
    const JointVector q = near(chain, q0, 0.1, rng);
    const Pose target = chain.fk(near(chain, q0, 0.3, rng), chain.ee_frame());
    JointVector g(6);
    ik.cost_gradient(target, q, q0, g);
    for (int j = 0; j < 6; ++j) {
      JointVector a = q, b = q;
      const double h = 1e-6;
      a[j] += h;
      b[j] -= h;
      const double fd = (ik.cost(target, a, q0) - ik.cost(target, b, q0)) / (2 * h);
      EXPECT_NEAR(g[j], fd, 1e-4 * std::max(1.0, std::abs(fd))) << "trial " << t << " joint " << j;
    }
  }
}

// The paper's cost alone settles off the target: its posture terms outweigh millimetres.
TEST(GradIk, PaperCostAloneSettlesOffTargetAndThePolishLandsIt) {
  const Chain chain = Chain::builtin(ArmId::kLeft);
  JointVector qt = rest(chain);
  qt[3] = 0.6;  // a forearm roll the centre term dislikes
  const Pose target = chain.fk(qt, chain.ee_frame());
  JointVector out(6);
  const IkStatus paper =
      solve_ticks(GradIk(chain, GradParams::paper()), target, rest(chain), out, 300);
  const IkStatus ours = solve_ticks(GradIk(chain), target, rest(chain), out, 300);
  EXPECT_GT(paper.pos_residual + 0.1 * paper.rot_residual, 1e-3);
  EXPECT_TRUE(ours.converged()) << ours.pos_residual << " " << ours.rot_residual;
}

TEST(GradIk, OneSolveMovesAtMostTheStepClamp) {
  const Chain chain = Chain::builtin(ArmId::kRight);
  const GradIk ik(chain);
  const JointVector q = rest(chain);
  const Pose now = chain.fk(q, chain.ee_frame());
  Pose far = now;
  far.pos += Eigen::Vector3d(0.0, 0.3, -0.1);
  JointVector out(6);
  const IkStatus st = ik.solve(far, q, out);
  EXPECT_TRUE(st.target_clamped);
  EXPECT_FALSE(st.converged());
  const double moved = (chain.fk(out, chain.ee_frame()).pos - now.pos).norm();
  EXPECT_LE(moved, ik.params().max_pos_diff + 2e-3);
  EXPECT_GT(moved, 0.05);
}

TEST(Ik, UnreachableTargetsGiveFiniteAnswersInsideLimitsAndSayTheyStalled) {
  for (ArmId arm : kArms) {
    const Chain chain = Chain::builtin(arm);
    Pose target = chain.fk(rest(chain), chain.ee_frame());
    target.pos += Eigen::Vector3d(0, 0, 2.0);  // two metres up: out of reach
    JointVector out(chain.dof());
    const DlsIk dls(chain, dls_params(chain));
    IkStatus st = solve_ticks(dls, target, rest(chain), out, 200);
    EXPECT_FALSE(st.converged());
    EXPECT_EQ(st.outcome, IkOutcome::kStalled) << ik_outcome_name(st.outcome);
    EXPECT_TRUE(out.allFinite());
    EXPECT_TRUE(chain.within_limits(out));
    EXPECT_GT(st.pos_residual, 1.0);
    if (chain.dof() == 6) {
      st = solve_ticks(GradIk(chain), target, rest(chain), out, 200);
      EXPECT_FALSE(st.converged());
      EXPECT_TRUE(out.allFinite());
      EXPECT_TRUE(chain.within_limits(out));
    }
  }
}

TEST(Ik, ASingularStartIsFlaggedAndTheStepStaysBounded) {
  // At q = 0 the manipulator's forearm-roll and wrist-rotate axes line up.
  const Chain chain = Chain::builtin(ArmId::kLeft);
  const DlsIk ik(chain, dls_params(chain));
  const JointVector zero = JointVector::Zero(6);
  Pose target = chain.fk(zero, chain.ee_frame());
  target.pos += Eigen::Vector3d(0, 0.02, 0);
  JointVector out(6);
  const IkStatus st = ik.solve(target, zero, out);
  EXPECT_TRUE(st.singular);
  EXPECT_LT(st.min_singular_value, ik.params().singular_threshold);
  EXPECT_TRUE(out.allFinite());
  EXPECT_LE((out - zero).cwiseAbs().maxCoeff(),
            ik.params().max_joint_velocity * ik.params().dt * ik.params().iterations + 1e-9);
}

TEST(Ik, RejectsNonFiniteAndMisshapenInputWithoutMoving) {
  const Chain chain = Chain::builtin(ArmId::kMiddle);
  const DlsIk dls(chain);
  const Chain left = Chain::builtin(ArmId::kLeft);
  const GradIk grad(left);
  const JointVector q = rest(chain);
  Pose target = chain.fk(q, chain.ee_frame());
  JointVector out = JointVector::Constant(7, 9.0);

  Pose bad = target;
  bad.pos[1] = std::numeric_limits<double>::quiet_NaN();
  IkStatus st = dls.solve(bad, q, out);
  EXPECT_EQ(st.outcome, IkOutcome::kRejected);
  EXPECT_EQ(st.error, IkInputError::kNonFiniteTarget);
  EXPECT_EQ(out, q);  // holds the start

  bad = target;
  bad.rot(0, 0) = std::numeric_limits<double>::infinity();
  EXPECT_EQ(dls.solve(bad, q, out).error, IkInputError::kNonFiniteTarget);
  bad = target;
  bad.rot *= 2.0;  // not a rotation
  EXPECT_EQ(dls.solve(bad, q, out).error, IkInputError::kNonFiniteTarget);

  JointVector nan_q = q;
  nan_q[4] = std::numeric_limits<double>::quiet_NaN();
  out = JointVector::Constant(7, 9.0);
  st = dls.solve(target, nan_q, out);
  EXPECT_EQ(st.error, IkInputError::kNonFiniteJoints);
  EXPECT_EQ(out, JointVector::Constant(7, 9.0));  // untouched

  EXPECT_EQ(dls.solve(target, JointVector::Zero(6), out).error, IkInputError::kWrongJointCount);
  EXPECT_EQ(grad.solve(target, JointVector::Zero(7), out).error, IkInputError::kWrongJointCount);
  bad = target;
  bad.pos[0] = -std::numeric_limits<double>::infinity();
  EXPECT_EQ(grad.solve(bad, rest(left), out).error, IkInputError::kNonFiniteTarget);
}

TEST(LookAt, GivesALevelPoseWatchingThePointAndTheAvArmReachesIt) {
  const Chain chain = Chain::builtin(ArmId::kMiddle);
  const Pose camera = chain.fk(rest(chain), chain.ee_frame());
  const Eigen::Vector3d point(0.1, 0.05, 0.05);  // on the table, in front of the arm
  const auto goal = look_at(camera, point, 0.35);
  ASSERT_TRUE(goal);
  EXPECT_NEAR((point - goal->pos).norm(), 0.35, 1e-12);
  EXPECT_NEAR(goal->rot.col(0).dot((point - goal->pos).normalized()), 1.0, 1e-12);
  EXPECT_NEAR(goal->rot.col(1).z(), 0.0, 1e-12);  // no roll
  EXPECT_GT(goal->rot.col(2).z(), 0.0);
  EXPECT_NEAR(goal->rot.determinant(), 1.0, 1e-12);

  JointVector out(7);
  const IkStatus st = solve_ticks(DlsIk(chain), *goal, rest(chain), out, 100);
  EXPECT_TRUE(st.converged()) << st.pos_residual << " " << st.rot_residual;
  const Pose seen = chain.fk(out, chain.ee_frame());
  const double off_axis =
      std::acos(std::min(1.0, seen.rot.col(0).dot((point - seen.pos).normalized())));
  EXPECT_LT(off_axis, 0.01);

  EXPECT_FALSE(look_at(camera, point, 0.0));
  EXPECT_FALSE(look_at(camera, Eigen::Vector3d(0, std::nan(""), 0), 0.3));
  // Straight down: still a valid rotation.
  const auto down = look_at(camera, camera.pos - Eigen::Vector3d(0, 0, 0.5), 0.2);
  ASSERT_TRUE(down);
  EXPECT_NEAR(down->rot.determinant(), 1.0, 1e-9);
}

TEST(Ik, SolvesAllocateNothing) {
  const Chain middle = Chain::builtin(ArmId::kMiddle);
  const Chain left = Chain::builtin(ArmId::kLeft);
  const DlsIk dls(middle);
  const GradIk grad(left);
  std::mt19937_64 rng(5);
  const Pose t7 = middle.fk(near(middle, rest(middle), 0.3, rng), middle.ee_frame());
  const Pose t6 = left.fk(near(left, rest(left), 0.3, rng), left.ee_frame());
  const JointVector q7 = rest(middle), q6 = rest(left);
  JointVector out7(7), out6(6);
  Pose pose;
  Jacobian jac;
  std::size_t allocations = 0;
  {
    testing::CountAllocations count;
    for (int i = 0; i < 100; ++i) {
      dls.solve(t7, q7, out7);
      grad.solve(t6, q6, out6);
      middle.fk_jacobian(q7, 3, pose, jac);
      (void)look_at(pose, t7.pos, 0.3);
    }
    allocations = count.allocations();
  }
  EXPECT_EQ(allocations, 0u);
}

}  // namespace
}  // namespace avaloha::kin
