// The teleoperation input without a backend (so it runs under the sanitizers too): the WebXR ->
// robot convention, the message rows, and the gate that turns bad messages away.
#include <gtest/gtest.h>

#include <cmath>

#include "host/teleop.hpp"

namespace avaloha::testing {
namespace {

namespace tp = host::teleop;

TEST(TeleopInput, WebXrForwardRightAndUpBecomeTheRobotsForwardRightAndUp) {
  // A head 1 m along WebXR's forward (-z), 0.5 m right (+x), 1.6 m up (+y).
  tp::XrPose p;
  p.position = {0.5, 1.6, -1.0};
  const kin::Pose r = tp::to_robot(p);
  EXPECT_NEAR(r.pos.x(), 1.0, 1e-12);                               // forward
  EXPECT_NEAR(r.pos.y(), -0.5, 1e-12);                              // right is -y (y is left)
  EXPECT_NEAR(r.pos.z(), 1.6, 1e-12);                               // up
  EXPECT_TRUE(r.rot.isApprox(Eigen::Matrix3d::Identity(), 1e-12));  // looking ahead: x, y, z
  // Turning the head 90 degrees left (about WebXR's +y) turns it about the robot's +z.
  p.orientation = {0, std::sin(M_PI / 4), 0, std::cos(M_PI / 4)};
  const kin::Pose turned = tp::to_robot(p);
  EXPECT_TRUE(turned.rot.col(0).isApprox(Eigen::Vector3d::UnitY(), 1e-12));  // now looks left
  const tp::XrPose back = tp::from_robot(turned);
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(back.position[static_cast<std::size_t>(k)], p.position[static_cast<std::size_t>(k)],
                1e-12);
  for (int k = 0; k < 4; ++k)
    EXPECT_NEAR(back.orientation[static_cast<std::size_t>(k)],
                p.orientation[static_cast<std::size_t>(k)], 1e-12);
}

tp::Message at(std::int64_t seq, double stamp_ms, double x) {
  tp::Message m;
  m.seq = seq;
  m.stamp_ms = stamp_ms;
  m.tracked = tp::kHeadTracked;
  m.head.position = {x, 1.6, 0};
  return m;
}

// The host's arrival time of a message sent at `ms` on the page's clock, when both agree.
std::int64_t ns(double ms) {
  return static_cast<std::int64_t>(ms * 1e6);
}

TEST(TeleopInput, TheGateTurnsAwayEachKindOfBadMessageAndCountsIt) {
  tp::InputGate gate;
  EXPECT_EQ(gate.check(at(1, 0, 0.0), ns(0)), tp::Rejection::kNone);
  EXPECT_EQ(gate.check(at(2, 10, 0.01), ns(10)), tp::Rejection::kNone);  // 1 m/s: a person
  tp::Message nan = at(3, 20, 0.02);
  nan.head.orientation[3] = std::nan("");
  EXPECT_EQ(gate.check(nan, ns(20)), tp::Rejection::kNonFinite);
  tp::Message squashed = at(3, 20, 0.02);
  squashed.head.orientation = {0, 0, 0, 0.5};  // not a unit quaternion
  EXPECT_EQ(gate.check(squashed, ns(20)), tp::Rejection::kNonFinite);
  EXPECT_EQ(gate.check(at(2, 20, 0.02), ns(20)), tp::Rejection::kOutOfOrder);  // seq again
  tp::Message pressed = at(3, 20, 0.02);
  pressed.trigger[1] = 1.5;
  EXPECT_EQ(gate.check(pressed, ns(20)), tp::Rejection::kRange);
  EXPECT_EQ(gate.check(at(3, 20, 1.0), ns(20)), tp::Rejection::kJump);  // 1 m in 10 ms
  EXPECT_FALSE(gate.discontinuity());
  // Half a second later the same place is reachable: accepted, and said to be a discontinuity
  // (the mapping re-anchors instead of jumping there).
  EXPECT_EQ(gate.check(at(4, 510, 1.0), ns(510)), tp::Rejection::kNone);
  EXPECT_TRUE(gate.discontinuity());
  EXPECT_EQ(gate.check(at(5, 520, 1.0), ns(520)), tp::Rejection::kNone);
  EXPECT_FALSE(gate.discontinuity());
  const auto& c = gate.counters();
  EXPECT_EQ(c.accepted, 4);
  EXPECT_EQ(c.non_finite, 2);
  EXPECT_EQ(c.out_of_order, 1);
  EXPECT_EQ(c.out_of_range, 1);
  EXPECT_EQ(c.jumps, 1);
  EXPECT_EQ(c.rejected(), 5);
}

TEST(TeleopInput, ForgedTimestampsNeitherOpenNorCloseTheGate) {
  // The page's clock jumps 10 s ahead while the hand jumps 0.4 m in one 20 ms message: the host
  // received it 20 ms after the last one, so it is a jump, whatever the stamp says.
  tp::InputGate gate;
  tp::Message first = at(1, 1000, 0.0), forged = at(2, 11'000, 0.4);
  EXPECT_EQ(gate.check(first, ns(0)), tp::Rejection::kNone);
  EXPECT_EQ(gate.check(forged, ns(20)), tp::Rejection::kJump);
  // The stamp going back (a clock stepped by NTP) is no reason to drop a good message.
  EXPECT_EQ(gate.check(at(3, 10, 0.01), ns(40)), tp::Rejection::kNone);
  // A burst after a gap: the messages held back arrive together; each is judged over the
  // interval they arrived in (the first over the gap, the rest over min_interval_ms).
  EXPECT_EQ(gate.check(at(4, 60, 0.30), ns(540)), tp::Rejection::kNone);   // 0.29 m in 0.5 s
  EXPECT_EQ(gate.check(at(5, 80, 0.31), ns(541)), tp::Rejection::kNone);   // 1 cm: in the slack
  EXPECT_EQ(gate.check(at(6, 100, 0.60), ns(542)), tp::Rejection::kJump);  // 0.29 m at once
  // An old message sent again (its pose from the start, a new seq) is as far as it is.
  EXPECT_EQ(gate.check(at(7, 120, 0.0), ns(560)), tp::Rejection::kJump);
}

TEST(TeleopInput, AMessageRoundTripsThroughItsRowAndABadRowIsNoMessage) {
  tp::Message m = at(42, 1234.5, 0.3);
  m.left.position = {0.1, 1.2, -0.3};
  m.tracked = tp::kHeadTracked | tp::kLeftTracked;
  m.trigger = {0.25, 0.75};
  m.grip = {1.0, 0.0};
  m.buttons = tp::kButtonA | tp::kButtonY;
  std::array<double, tp::kMessageWidth> row{};
  tp::to_row(m, row);
  tp::Message back;
  ASSERT_TRUE(tp::from_row(row, back));
  EXPECT_EQ(back.seq, 42);
  EXPECT_EQ(back.buttons, m.buttons);
  EXPECT_EQ(back.tracked, m.tracked);
  EXPECT_EQ(back.left.position, m.left.position);
  EXPECT_EQ(back.trigger, m.trigger);
  row[28] = 1.5;  // buttons must be whole
  EXPECT_FALSE(tp::from_row(row, back));
  row[28] = 0;
  row[23] = 9;  // three tracked bits at most
  EXPECT_FALSE(tp::from_row(row, back));
  EXPECT_FALSE(tp::from_row(std::span<const double>(row).first(10), back));
}

}  // namespace
}  // namespace avaloha::testing
