// Shared control without a backend: which controller commands each arm tick by tick, the
// takeover anchored on what the arm holds (its pose and its gripper), and the hand-back that
// restarts the policy before it decides.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "host/kin/chain.hpp"
#include "host/shared_control.hpp"
#include "host/teleop.hpp"

namespace avaloha::testing {
namespace {

namespace tp = host::teleop;

constexpr std::int64_t kPeriodNs = 20'000'000;

// A policy that moves every joint but the gripper a little each tick and notes, in order, each
// resume and each decide.
class MovingPolicy final : public host::Controller {
 public:
  const char* name() const noexcept override { return "moving"; }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    events.push_back("decide " + std::to_string(in.tick));
    for (std::size_t a = 0; a < in.arms.size(); ++a) {
      for (int j = 0; j < in.arms[a].count; ++j)
        out.q[a][static_cast<std::size_t>(j)] = in.arms[a].position[static_cast<std::size_t>(j)] +
                                                (j + 1 < in.arms[a].count ? 0.001 : 0.0);
      out.valid[a] = true;
    }
    return true;
  }
  void resume(const host::TickInput& now) noexcept override {
    events.push_back("resume " + std::to_string(now.tick));
  }
  std::vector<std::string> events;
};

// Three arms (left, right, AV) that are where they were told: measured = target.
struct Robot {
  std::vector<hal::JointState> arms = std::vector<hal::JointState>(3);
  std::vector<std::array<double, hal::kMaxArmJoints>> targets =
      std::vector<std::array<double, hal::kMaxArmJoints>>(3);
  Robot() {
    const kin::ArmId ids[] = {kin::ArmId::kLeft, kin::ArmId::kRight, kin::ArmId::kMiddle};
    for (int a = 0; a < 3; ++a) {
      const kin::JointVector q = kin::home_pose(ids[a]);
      arms[a].count = 7;
      for (int j = 0; j < 7; ++j)
        arms[a].position[j] = j < q.size() ? q[j] : 0.0;
      if (a < 2) arms[a].position[6] = 0.2;  // the grippers nearly closed (holding something)
      for (int j = 0; j < 7; ++j)
        targets[a][j] = arms[a].position[j];
    }
  }
  host::TickInput input(std::int64_t tick) const {
    host::TickInput in;
    in.tick = tick;
    in.now_ns = tick * kPeriodNs;
    in.arms = arms;
    in.targets = targets;
    return in;
  }
  // The loop's part: joint commands are taken as they are; this test's Cartesian goals only at
  // the tick they are checked, so the arm stays where it is for them.
  void apply(const host::Command& c) {
    for (std::size_t a = 0; a < 3; ++a)
      if (c.valid[a])
        for (int j = 0; j < 7; ++j) {
          targets[a][j] = c.q[a][j];
          arms[a].position[j] = c.q[a][j];
        }
  }
};

// The right controller held still, its grip held over [from, to) ticks, its trigger from
// `trigger(tick)`; one message a tick, arriving at the tick's time.
template <class Trigger>
std::vector<tp::TimedMessage> right_grip(int ticks, int from, int to, Trigger trigger) {
  std::vector<tp::TimedMessage> out;
  for (int k = 0; k < ticks; ++k) {
    tp::TimedMessage m;
    m.arrive_ns = k * kPeriodNs;
    m.message.seq = k + 1;
    m.message.stamp_ms = 1000.0 + 20.0 * k;
    m.message.tracked = tp::kHeadTracked | tp::kLeftTracked | tp::kRightTracked;
    m.message.head.position = {0, 1.6, 0};
    m.message.right.position = {0.2, 1.2, -0.3};
    m.message.left.position = {-0.2, 1.2, -0.3};
    m.message.grip[1] = k >= from && k < to ? 1.0 : 0.0;
    m.message.trigger[1] = trigger(k);
    out.push_back(m);
  }
  return out;
}

tp::TeleopParams shared_params() {
  tp::TeleopParams p;
  p.shared = true;
  p.head = false;
  return p;
}

const tp::TeleopArms kArms = [] {
  tp::TeleopArms a;
  a.follower = {0, 1};
  a.av = 2;
  return a;
}();

TEST(SharedControl, ThePolicyDrivesUntilAGripTakesItsArmAndOnlyThatArm) {
  tp::TraceSource source(right_grip(40, 10, 20, [](int) { return 0.0; }));
  tp::TeleopController op(kArms, shared_params(), source);
  MovingPolicy policy;
  tp::SharedController shared(policy, op, kArms);
  Robot robot;
  shared.start(robot.input(0));
  EXPECT_EQ(op.status().phase, tp::Phase::kRecording) << "a shared run records from the start";
  for (std::int64_t t = 0; t < 40; ++t) {
    host::Command cmd;
    const auto before = robot.targets;
    ASSERT_TRUE(shared.decide(robot.input(t), cmd));
    const bool held = t >= 10 && t < 20;
    EXPECT_EQ(shared.commanders()[1], held ? tp::Commander::kOperator : tp::Commander::kPolicy)
        << t;
    EXPECT_EQ(shared.commanders()[0], tp::Commander::kPolicy) << t;
    EXPECT_TRUE(cmd.valid[0]) << "the left arm stays the policy's, tick " << t;
    EXPECT_DOUBLE_EQ(cmd.q[0][0], before[0][0] + 0.001) << t;
    // Held with the hand still: the joints it held (the policy's would have moved them on).
    ASSERT_TRUE(cmd.valid[1]) << t;
    EXPECT_DOUBLE_EQ(cmd.q[1][0], before[1][0] + (held ? 0.0 : 0.001)) << t;
    // The policy is asked every tick, held or not: its proposal is what it would have done.
    EXPECT_TRUE(shared.proposal().valid[1]) << t;
    robot.apply(cmd);
  }
  EXPECT_EQ(shared.counters().takeovers, 1);
  EXPECT_EQ(shared.counters().handbacks, 1);
  EXPECT_EQ(shared.counters().operator_ticks[1], 10);
  EXPECT_EQ(op.status().takeovers[1], 1);
}

TEST(SharedControl, ATakeoverHoldsTheArmsJointsAndGripperUntilTheOperatorMovesThem) {
  // The trigger, released at the takeover (an open hand), is pulled in steps of 0.1 from tick 12:
  // the gripper holds 0.2 (closed on something) until 1 - trigger comes within 0.05 of it. From
  // tick 25 the hand is 5 cm further right.
  auto messages =
      right_grip(32, 10, 32, [](int k) { return k < 12 ? 0.0 : std::min(1.0, 0.1 * (k - 12)); });
  for (int k = 25; k < 32; ++k)
    messages[static_cast<std::size_t>(k)].message.right.position[0] += 0.05;
  tp::TraceSource source(messages);
  tp::TeleopController op(kArms, shared_params(), source);
  MovingPolicy policy;
  tp::SharedController shared(policy, op, kArms);
  Robot robot;
  shared.start(robot.input(0));
  const kin::Chain right = kin::Chain::builtin(kin::ArmId::kRight);
  std::array<double, hal::kMaxArmJoints> taken{};
  for (std::int64_t t = 0; t < 32; ++t) {
    host::Command cmd;
    if (t == 10) taken = robot.targets[1];
    ASSERT_TRUE(shared.decide(robot.input(t), cmd));
    if (t < 10) {
      robot.apply(cmd);
      continue;
    }
    const double trigger = t < 12 ? 0.0 : std::min(1.0, 0.1 * (t - 12));
    const bool caught = t >= 20;  // 1 - 0.7 = 0.3 is not within 0.05 of 0.2; 1 - 0.8 is
    EXPECT_EQ(op.status().grip_caught[1], caught) << t;
    const double gripper = caught ? 1.0 - trigger : 0.2;
    if (t < 25) {
      // The hand is still: exactly the joints the arm held when it was taken.
      ASSERT_TRUE(cmd.valid[1]) << t;
      for (int j = 0; j < 6; ++j)
        EXPECT_EQ(cmd.q[1][j], taken[j]) << t;
      EXPECT_NEAR(cmd.q[1][6], gripper, 1e-12) << t;
      robot.apply(cmd);
      continue;
    }
    // Moved: a Cartesian goal 5 cm from the taken pose (reached at the targets' speed limit,
    // 2 cm a tick), for the IK stage.
    ASSERT_FALSE(cmd.valid[1]) << t;
    ASSERT_EQ(cmd.cartesian[1].kind, host::CartesianTarget::Kind::kPose) << t;
    const kin::Pose held = tp::end_effector(right, std::span<const double>(taken.data(), 7));
    const auto& p = cmd.cartesian[1].position;
    const double moved = (Eigen::Vector3d(p[0], p[1], p[2]) - held.pos).norm();
    EXPECT_NEAR(moved, std::min(0.05, 0.02 * static_cast<double>(t - 24)), 1e-6) << t;
    EXPECT_NEAR(cmd.cartesian[1].gripper, gripper, 1e-12) << t;
  }
}

TEST(SharedControl, AHandBackRestartsThePolicyBeforeItDecidesFromThatTick) {
  tp::TraceSource source(right_grip(30, 5, 15, [](int) { return 0.0; }));
  tp::TeleopController op(kArms, shared_params(), source);
  MovingPolicy policy;
  tp::SharedController shared(policy, op, kArms);
  Robot robot;
  shared.start(robot.input(0));
  for (std::int64_t t = 0; t < 30; ++t) {
    host::Command cmd;
    shared.decide(robot.input(t), cmd);
    robot.apply(cmd);
  }
  // Resumed once, at the first tick the grip was released, and before that tick's decide.
  std::vector<std::string> resumes;
  for (std::size_t k = 0; k < policy.events.size(); ++k)
    if (policy.events[k].rfind("resume", 0) == 0) {
      resumes.push_back(policy.events[k]);
      ASSERT_LT(k + 1, policy.events.size());
      EXPECT_EQ(policy.events[k + 1], "decide 15");
    }
  EXPECT_EQ(resumes, std::vector<std::string>{"resume 15"});
}

TEST(SharedControl, QuietInputHandsBackInsteadOfStoppingTheRun) {
  // The grip held, then the messages stop at tick 12: 200 ms later the arm is the policy's again,
  // and the run goes on (a teleop run would stop 1.5 s after the last message).
  auto messages = right_grip(12, 5, 12, [](int) { return 0.0; });
  tp::TraceSource source(messages);
  tp::TeleopController op(kArms, shared_params(), source);
  MovingPolicy policy;
  tp::SharedController shared(policy, op, kArms);
  Robot robot;
  shared.start(robot.input(0));
  for (std::int64_t t = 0; t < 200; ++t) {
    host::Command cmd;
    shared.decide(robot.input(t), cmd);
    robot.apply(cmd);
    if (t == 11) {
      EXPECT_EQ(shared.commanders()[1], tp::Commander::kOperator);
    }
  }
  EXPECT_EQ(shared.commanders()[1], tp::Commander::kPolicy);
  EXPECT_EQ(op.status().phase, tp::Phase::kRecording);
  EXPECT_FALSE(shared.finished());
  EXPECT_EQ(shared.counters().handbacks, 1);
}

}  // namespace
}  // namespace avaloha::testing
