// The host loop over the simulated backend (lockstep): determinism and no allocation per tick.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

#include "host/controllers.hpp"
#include "host/kin_solver.hpp"
#include "host/loop.hpp"
#include "sim/robot.hpp"
#include "support/count_allocations.hpp"

namespace avaloha::testing {
namespace {

class Keep final : public host::TickSink {
 public:
  explicit Keep(std::size_t n) { rows.reserve(n); }
  void on_tick(const host::TickRecord& r) noexcept override {
    if (rows.size() < rows.capacity()) rows.push_back(r);
    if (r.tick == count_from) counting = std::make_unique<CountAllocations>();
    if (r.tick == count_to && counting) {
      allocations = counting->allocations();
      counting.reset();
    }
  }
  std::vector<host::TickRecord> rows;
  std::int64_t count_from = -1, count_to = -1;
  std::unique_ptr<CountAllocations> counting;
  std::size_t allocations = 0;
};

// A wave on every joint of the three arms, inside their ranges.
std::vector<std::vector<double>> wave(int ticks) {
  std::vector<std::vector<double>> rows;
  for (int t = 0; t < ticks; ++t) {
    std::vector<double> r(21);
    for (int j = 0; j < 21; ++j)
      r[j] = (j == 6 || j == 13) ? 0.5 + 0.4 * std::sin(0.1 * t) : 0.2 * std::sin(0.05 * t + j);
    r[15] = -0.8 + r[15];  // AV shoulder/elbow around their rest
    r[16] = 0.8 + r[16];
    rows.push_back(r);
  }
  return rows;
}

std::vector<host::TickRecord> run_sim(std::uint64_t seed, int ticks, bool render) {
  sim::SimRobotOptions o;
  o.seed = seed;
  o.render = render;
  o.width = 64;
  o.height = 48;
  sim::SimRobot robot(o);
  host::ReplayController replay(wave(ticks));
  Keep keep(ticks);
  host::LoopConfig lc;
  lc.period_ns = 40'000'000;
  host::Loop loop(lc, robot.arms(), robot.cameras(), robot.clock(), replay, &keep);
  EXPECT_EQ(loop.run(), host::StopReason::kControllerFinished) << loop.why();
  EXPECT_EQ(loop.ticks(), ticks);
  return keep.rows;
}

TEST(HostLoopSim, SameSeedGivesByteIdenticalJointDataAndActions) {
  const auto a = run_sim(11, 200, false), b = run_sim(11, 200, false);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(0, std::memcmp(a[i].position.data(), b[i].position.data(), sizeof a[i].position))
        << "tick " << i;
    ASSERT_EQ(0, std::memcmp(a[i].velocity.data(), b[i].velocity.data(), sizeof a[i].velocity))
        << "tick " << i;
    ASSERT_EQ(0, std::memcmp(a[i].command.data(), b[i].command.data(), sizeof a[i].command))
        << "tick " << i;
    ASSERT_EQ(a[i].now_ns, b[i].now_ns);
  }
  // The arms followed the wave: the loop really drove the simulation.
  EXPECT_GT(std::abs(a.back().position[0] - a.front().position[0]) + std::abs(a[100].position[0]),
            0.05);
  EXPECT_EQ(a[1].now_ns - a[0].now_ns, 40'000'000);  // the simulated clock moves by the period
}

TEST(HostLoopSim, ThousandTicksAllocateNothing) {
  for (bool render : {false, true}) {
    sim::SimRobotOptions o;
    o.render = render;
    o.width = 32;
    o.height = 24;
    sim::SimRobot robot(o);
    host::ReplayController replay(wave(render ? 260 : 1030));
    Keep keep(render ? 260 : 1030);
    keep.count_from = 10;
    keep.count_to = render ? 260 - 1 : 1010;
    host::Loop loop(host::LoopConfig{}, robot.arms(), robot.cameras(), robot.clock(), replay,
                    &keep);
    ASSERT_EQ(loop.run(), host::StopReason::kControllerFinished) << loop.why();
    EXPECT_EQ(keep.allocations, 0u) << (render ? "with six cameras rendered" : "physics only");
  }
}

TEST(HostLoopSim, LookAtTargetsAreSolvedInTheLoopAndTheZedWatchesEachPoint) {
  sim::SimRobotOptions o;
  o.render = false;
  o.seed = 5;
  sim::SimRobot robot(o);
  const std::vector<std::array<double, 3>> points = {
      {0.0, 0.1, 0.05}, {-0.15, 0.0, 0.05}, {0.15, 0.05, 0.1}};
  const int per_point = 40;
  host::GazeController gaze(2, points, per_point, 0.35);
  host::KinSolver ik = host::KinSolver::for_arm_names({"left", "right", "middle"});
  Keep keep(points.size() * per_point);
  keep.count_from = 5;
  keep.count_to = per_point * 3 - 2;
  host::Loop loop(host::LoopConfig{}, robot.arms(), {}, robot.clock(), gaze, &keep);
  loop.set_cartesian_solver(&ik);
  ASSERT_EQ(loop.run(), host::StopReason::kControllerFinished) << loop.why();
  EXPECT_EQ(loop.safety().ik_solves, 3 * per_point);
  EXPECT_EQ(loop.safety().ik_failures, 0);
  EXPECT_EQ(loop.timing()[host::Stage::kIk].count(), 3 * per_point);
  EXPECT_EQ(keep.allocations, 0u) << "the IK stage allocates nothing";
  // At the end of each point's ticks the ZED (FK of the measured joints) looks at the point.
  const kin::Chain av = kin::Chain::builtin(kin::ArmId::kMiddle);
  for (std::size_t i = 0; i < points.size(); ++i) {
    const auto& r = keep.rows[(i + 1) * per_point - 1];
    kin::JointVector q(7);
    for (int j = 0; j < 7; ++j)
      q[j] = r.position[14 + j];
    const kin::Pose cam = av.fk(q, av.ee_frame());
    const Eigen::Vector3d to = Eigen::Vector3d(points[i][0], points[i][1], points[i][2]) - cam.pos;
    const double angle = std::acos(std::clamp(cam.rot.col(0).dot(to.normalized()), -1.0, 1.0));
    EXPECT_LT(angle, 0.1) << "point " << i;
    EXPECT_NEAR(to.norm(), 0.35, 0.05) << "point " << i;
  }
  // The manipulators held their start.
  EXPECT_NEAR(keep.rows.back().command[0], keep.rows.front().command[0], 1e-12);
}

}  // namespace
}  // namespace avaloha::testing
