// Shared control on the simulated robot through the session: a driving controller (here a
// replayed trajectory, so its proposals are known), an operator trace that takes the right arm
// and the camera over for a second and hands them back, the episode's intervention flags and
// policy proposals, and the episode replayed bit for bit from its recorded input.
#include <gtest/gtest.h>

#include <avaloha_lcm/joint_command_t.hpp>
#include <cmath>
#include <filesystem>
#include <lcm/lcm-cpp.hpp>
#include <string>
#include <vector>

#include "app/session.hpp"
#include "app/teleop_inputs.hpp"
#include "host/episode_reader.hpp"
#include "host/kin/chain.hpp"
#include "host/teleop.hpp"
#include "protocol/robot_description.hpp"
#include "support/same_episode.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
namespace tp = host::teleop;

constexpr int kTicks = 150;           // 3 s at 50 Hz
constexpr int kFrom = 50, kTo = 100;  // the grip held over [1 s, 2 s)
constexpr double kEncoderTick = 2 * M_PI / 4096;

// The driving controller's trajectory: every arm at its home pose, the right arm's waist and
// shoulder swinging (0.2 rad, 2 s period) mid-motion when the operator takes it.
std::vector<std::vector<double>> swing() {
  std::vector<std::vector<double>> rows;
  const kin::ArmId ids[] = {kin::ArmId::kLeft, kin::ArmId::kRight, kin::ArmId::kMiddle};
  for (int t = 0; t < kTicks; ++t) {
    std::vector<double> row;
    for (int a = 0; a < 3; ++a) {
      const kin::JointVector q = kin::home_pose(ids[a]);
      for (int j = 0; j < 7; ++j) {
        double v = j < q.size() ? q[j] : 0.5;  // the manipulators' grippers half open
        if (a == 1 && j < 2) v += 0.2 * std::sin(2 * M_PI * t / 100.0);
        row.push_back(v);
      }
    }
    rows.push_back(row);
  }
  return rows;
}

// Both controllers and the head tracked and still; the right grip held over [kFrom, kTo) ticks,
// its trigger half pulled (the gripper's half-open opening: caught at once).
std::vector<tp::TimedMessage> operator_trace() {
  std::vector<tp::TimedMessage> out;
  for (int k = 0; k < kTicks; ++k) {
    tp::TimedMessage m;
    m.arrive_ns = static_cast<std::int64_t>(k) * 20'000'000;
    m.message.seq = k + 1;
    m.message.stamp_ms = 3000.0 + 20.0 * k;
    m.message.tracked = tp::kHeadTracked | tp::kLeftTracked | tp::kRightTracked;
    m.message.head.position = {0, 1.6, 0};
    m.message.left.position = {-0.2, 1.2, -0.3};
    m.message.right.position = {0.2, 1.2, -0.3};
    m.message.grip[1] = k >= kFrom && k < kTo ? 1.0 : 0.0;
    m.message.trigger[1] = 0.5;
    out.push_back(m);
  }
  return out;
}

app::RunConfig shared_config(const fs::path& dir) {
  app::RunConfig c;
  c.backend = app::BackendKind::kSim;
  c.task = "peg_insertion";
  c.seed = 4;
  c.ticks = kTicks;
  c.period_ms = 20;
  c.controller.type = app::ControllerType::kReplay;
  c.controller.rows = swing();
  c.controller.shared = true;
  c.controller.teleop.hands = tp::Hands::kControllers;
  c.controller.teleop.head = true;
  app::write_teleop_trace((dir / "operator.csv").string(), operator_trace());
  c.controller.teleop.trace = (dir / "operator.csv").string();
  c.record.episode = (dir / "episode.hdf5").string();
  c.out = (dir / "out").string();
  return c;
}

double at(const std::vector<double>& m, int cols, int row, int col) {
  return m[static_cast<std::size_t>(row * cols + col)];
}

TEST(SharedSession, TheOperatorTakesAnArmMidMotionWithoutAJumpAndEveryTickSaysWhoCommanded) {
  const auto dir = scratch("shared");
  app::RunConfig c = shared_config(dir);
  c.telemetry = app::TelemetryConfig{"memq://", "T_", (dir / "run.lcmlog").string()};
  app::Session s(c, "test");
  const app::RunReport r = s.run();
  ASSERT_TRUE(r.ok) << r.why << r.episode_error;
  EXPECT_EQ(r.json["shared"]["takeovers"], 2) << "the right arm and the camera";
  EXPECT_EQ(r.json["shared"]["handbacks"], 2);
  EXPECT_EQ(r.json["teleop"]["shared"]["right"], "policy");
  // The takeover's tick is timed from the engaging message to the bus (the right arm and the
  // camera in one tick: one sample; its figure is a benchmark's, docs/BENCHMARKS.md).
  const auto& engage = s.loop().timing()[host::Stage::kEngageToWrite];
  EXPECT_EQ(engage.count(), 1);
  EXPECT_GE(engage.min(), 0);

  const host::EpisodeReader e(r.episode_path);
  ASSERT_EQ(e.ticks(), kTicks);
  std::int64_t rows = 0;
  int who_cols = 0, prop_cols = 0;
  const auto who = e.matrix("observations/intervention", rows, who_cols);
  ASSERT_EQ(rows, kTicks);
  ASSERT_EQ(who_cols, 3) << "left, right, AV";
  const auto proposal = e.matrix("policy_action", rows, prop_cols);
  ASSERT_EQ(prop_cols, 21);
  // One block of operator ticks on the right arm and the camera, where the grip was held.
  int first = -1, last = -1;
  for (int t = 0; t < kTicks; ++t) {
    EXPECT_EQ(at(who, 3, t, 0), 0.0) << "the left arm is never taken, tick " << t;
    EXPECT_EQ(at(who, 3, t, 1), at(who, 3, t, 2)) << "the camera goes with the grip, tick " << t;
    if (at(who, 3, t, 1) == 1.0) {
      if (first < 0) first = t;
      EXPECT_TRUE(last < 0 || last == t - 1) << "one block";
      last = t;
    }
  }
  ASSERT_GE(first, 0);
  EXPECT_NEAR(first, kFrom, 1);
  EXPECT_NEAR(last, kTo - 1, 1);
  // LCM's joint command says who commanded each arm, as the episode does (the log has every
  // tick: its queue holds more than the run's 150).
  lcm::LogFile log((dir / "run.lcmlog").string(), "r");
  ASSERT_TRUE(log.good());
  int logged = 0, operated = 0;
  while (const lcm::LogEvent* ev = log.readNextEvent()) {
    if (ev->channel != "T_JOINT_COMMAND") continue;
    avaloha_lcm::joint_command_t m;
    ASSERT_EQ(m.decode(ev->data, 0, ev->datalen), ev->datalen);
    ASSERT_EQ(m.num_arms, 3);
    for (int a = 0; a < 3; ++a)
      EXPECT_EQ(m.operated[a], at(who, 3, static_cast<int>(m.tick), a)) << m.tick << " " << a;
    ++logged;
    operated += m.operated[1];
  }
  EXPECT_EQ(logged, kTicks);
  EXPECT_EQ(operated, last - first + 1);
  // The policy's proposal is recorded every tick, overridden or not: the replayed row.
  const auto rows_in = swing();
  for (int t = 0; t < kTicks; ++t)
    for (int j = 0; j < 21; ++j)
      ASSERT_EQ(at(proposal, 21, t, j), static_cast<float>(rows_in[t][j])) << t << " " << j;
  // Taken mid-swing, with the hand still: the command goes back to where the policy left it and
  // stays there for as long as the operator holds the arm. The only motion on the way is the
  // safety envelope's braking: a joint moving at v stops within v^2 / 2a (its acceleration
  // bound) and one tick at v; nothing else moves, to one encoder tick.
  const int n = e.joints();
  const double dt = 0.02;
  const auto names = e.text_list_attribute("joint_names");
  const auto q = [&](int t, int j) { return at(e.qpos(), n, t, 7 + j); };
  const auto cmd = [&](int t, int j) { return at(e.action(), n, t, 7 + j); };
  double lag = 0;
  for (int j = 0; j < 6; ++j) {
    const std::string joint = names[static_cast<std::size_t>(7 + j)].substr(6);  // "right_"
    const double v = std::abs(cmd(first - 1, j) - cmd(first - 2, j)) / dt;
    const double stop = v * v / (2 * protocol::motion_limits(joint).acceleration) + v * dt;
    const double lo = std::min(q(first - 1, j), cmd(first - 1, j)) - stop - kEncoderTick;
    const double hi = std::max(q(first - 1, j), cmd(first - 1, j)) + stop + kEncoderTick;
    lag = std::max(lag, std::abs(cmd(first - 1, j) - q(first - 1, j)));
    double moved = 0, beyond = 0;
    for (int t = first; t <= last; ++t) {
      moved = std::max(moved, std::abs(cmd(t, j) - cmd(first - 1, j)));
      beyond = std::max({beyond, lo - q(t, j), q(t, j) - hi});
      if (t >= first + 5) {
        EXPECT_NEAR(cmd(t, j), cmd(first - 1, j), kEncoderTick) << joint << t;
      }
    }
    std::cout << "takeover mid-swing, " << joint << " at " << v << " rad/s: the command moved "
              << moved << " rad (braking allows " << stop << "), the joint went "
              << std::max(0.0, beyond) << " rad beyond that\n";
    EXPECT_LE(moved, stop + kEncoderTick) << joint;
    EXPECT_LE(beyond, 0.0) << joint;
  }
  EXPECT_GT(lag, 10 * kEncoderTick) << "taken while moving";
  // Under the policy, the written command is its proposal (once the start's move to the first
  // row, which the joint envelope slows, is over).
  for (int t = first - 10; t < first; ++t)
    for (int j = 0; j < 7; ++j)
      EXPECT_FLOAT_EQ(static_cast<float>(at(e.action(), n, t, 7 + j)), at(proposal, 21, t, 7 + j));
}

TEST(SharedSession, ASharedEpisodeReplaysBitForBitFromItsRecordedInput) {
  const auto dir = scratch("shared_replay");
  app::RunConfig c = shared_config(dir);
  app::RunReport first;
  {
    app::Session s(c, "test");
    first = s.run();
  }
  ASSERT_TRUE(first.ok) << first.why;
  c.controller.teleop.trace.clear();
  c.controller.teleop.inputs_from = first.episode_path;
  c.record.episode = (dir / "again.hdf5").string();
  app::Session s(c, "test");
  const app::RunReport again = s.run();
  ASSERT_TRUE(again.ok) << again.why;
  expect_same_episode(first.episode_path, again.episode_path,
                      {"observations/intervention", "policy_action", "teleop/messages"});
  const host::EpisodeReader a(first.episode_path), b(again.episode_path);
  EXPECT_EQ(a.text_attribute("sha256"), b.text_attribute("sha256"));
}

TEST(SharedSession, ButtonYThrowsASharedEpisodeAwayAndATeleopRunCannotBeShared) {
  const auto dir = scratch("shared_discard");
  app::RunConfig c = shared_config(dir);
  auto trace = operator_trace();
  trace[120].message.buttons = tp::kButtonY;
  app::write_teleop_trace((dir / "operator.csv").string(), trace);
  app::Session s(c, "test");
  const app::RunReport r = s.run();
  EXPECT_EQ(r.json["teleop"]["phase"], "discarded");
  EXPECT_FALSE(fs::exists(dir / "episode.hdf5"));
  EXPECT_FALSE(fs::exists(dir / "episode.hdf5.partial"));

  c.controller.type = app::ControllerType::kTeleop;
  try {
    c.validate("cfg.json");
    FAIL() << "a shared teleop run was accepted";
  } catch (const app::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("controller.shared"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace avaloha::testing
