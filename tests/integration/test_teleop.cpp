// Teleoperation on the simulated robot: recorded head traces drive the AV arm through the
// session (gate, gestures, clutch, watchdog, IK, recording), and a session replays from the
// input stream its episode recorded.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include "app/fwsim_process.hpp"
#include "app/session.hpp"
#include "app/teleop_inputs.hpp"
#include "app/teleop_sessions.hpp"
#include "host/episode_reader.hpp"
#include "host/kin/chain.hpp"
#include "host/teleop.hpp"
#include "protocol/robot_description.hpp"
#include "support/scratch.hpp"
#ifdef AVALOHA_WITH_LEROBOT
#include "app/episode_formats.hpp"
#include "app/lerobot_dataset.hpp"
#include "app/lerobot_recorder.hpp"
#include "parquet/parquet.hpp"
#endif

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
namespace tp = host::teleop;

// The ZED centre at the AV arm's start pose (what the simulation starts in).
kin::Pose camera_at_home() {
  const kin::Chain c = kin::Chain::builtin(kin::ArmId::kMiddle);
  return c.fk(kin::home_pose(kin::ArmId::kMiddle), c.ee_frame());
}

// A head with the camera's tilt, somewhere in the headset's world, turned by `yaw` about gravity
// and by `pitch` about its own left axis, moved by `offset` (robot-frame axes: x forward).
tp::XrPose head_pose(double yaw, double pitch, const Eigen::Vector3d& offset) {
  kin::Pose h;
  h.rot = Eigen::AngleAxisd(0.4 + yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
          camera_at_home().rot * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY());
  h.pos = Eigen::Vector3d(0.2, -0.1, 1.6) + offset;
  return tp::from_robot(h);
}

// Messages every `dt_ms` of a head that follows `motion(t)`, with buttons from `buttons(t)`.
template <class Motion, class Buttons>
std::vector<tp::TimedMessage> trace(double seconds, double dt_ms, Motion motion, Buttons buttons) {
  std::vector<tp::TimedMessage> out;
  for (int k = 0; k * dt_ms <= seconds * 1e3; ++k) {
    const double t = k * dt_ms / 1e3;
    tp::TimedMessage m;
    m.arrive_ns = std::llround(k * dt_ms * 1e6);
    m.message.seq = k + 1;
    m.message.stamp_ms = 5000.0 + k * dt_ms;
    m.message.tracked = tp::kHeadTracked;
    m.message.head = motion(t, m.message);
    m.message.buttons = buttons(t);
    out.push_back(m);
  }
  return out;
}

std::uint32_t press_a_then_b(double t, double end) {
  return (t >= 0.2 && t < 0.3 ? tp::kButtonA : 0u) | (t >= end ? tp::kButtonB : 0u);
}

app::RunConfig teleop_config(const fs::path& dir, const std::string& trace_file) {
  app::RunConfig c;
  c.backend = app::BackendKind::kSim;
  c.task = "peg_insertion";
  c.seed = 3;
  c.controller.type = app::ControllerType::kTeleop;
  c.controller.teleop.trace = trace_file;
  c.controller.teleop.hands = host::teleop::Hands::kHold;
  c.ik.position_integral = 0.2;  // the servos sag: the gaze is held on the measured camera
  c.record.episode = (dir / "episode.hdf5").string();
  c.out = (dir / "out").string();
  return c;
}

app::RunReport run(const app::RunConfig& c) {
  app::Session s(c, "test");
  return s.run();
}

// The middle arm's columns of a (ticks x joints) matrix.
kin::JointVector middle_row(const std::vector<double>& m, int joints, std::int64_t tick) {
  kin::JointVector q(7);
  for (int j = 0; j < 7; ++j)
    q[j] = m[static_cast<std::size_t>(tick * joints + 14 + j)];
  return q;
}

TEST(Teleop, AHeadTraceDrivesTheSimulatedCameraToTheMappedTarget) {
  const auto dir = scratch("head");
  // Start, then turn the head 0.3 rad left, pitch 0.15 rad down and move 4 cm forward in 1 s;
  // hold there 2 s; stop.
  const auto target_offset = Eigen::Vector3d(0.04, 0.0, 0.0);
  const auto messages = trace(
      4.0, 1000.0 / 72,
      [&](double t, tp::Message&) {
        const double s = std::clamp((t - 0.5) / 1.0, 0.0, 1.0);
        return head_pose(0.3 * s, 0.15 * s, target_offset * s);
      },
      [](double t) { return press_a_then_b(t, 3.9); });
  app::write_teleop_trace((dir / "head.csv").string(), messages);
  const app::RunReport r = run(teleop_config(dir, (dir / "head.csv").string()));
  ASSERT_TRUE(r.ok) << r.why << r.episode_error;
  ASSERT_EQ(r.json["teleop"]["phase"], "saved");
  EXPECT_GT(r.json["teleop"]["accepted"].get<int>(), 270);  // those before the stop
  EXPECT_EQ(r.json["teleop"]["rejected"]["jump"], 0);
  const host::EpisodeReader e(r.episode_path);
  ASSERT_GT(e.ticks(), 80);
  // The mapped target: the camera at the start turned by the head's motion since the start
  // (yaw about gravity, pitch about the camera's own left axis, the offset along its heading).
  const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
  // Anchored where the camera was commanded at the start: the start pose (sim starts there).
  const kin::Pose c0 = camera_at_home();
  const kin::Pose h0 = tp::to_robot(head_pose(0, 0, Eigen::Vector3d::Zero()));
  const kin::Pose h1 = tp::to_robot(head_pose(0.3, 0.15, target_offset));
  kin::Pose want;
  want.rot = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix() * c0.rot *
             Eigen::AngleAxisd(0.15, Eigen::Vector3d::UnitY());
  // The headset's world is turned 0.4 rad from the robot's: its motion arrives turned back.
  want.pos = c0.pos + Eigen::AngleAxisd(-0.4, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                          (h1.pos - h0.pos);
  // Where the camera is at the end of the 2 s hold.
  const kin::Pose got = chain.fk(middle_row(e.qpos(), e.joints(), e.ticks() - 1), chain.ee_frame());
  const double pos_err = (got.pos - want.pos).norm();
  const double rot_err = kin::rotation_error(want.rot, got.rot).norm();
  std::cout << "camera vs mapped target after the hold: " << pos_err * 1e3 << " mm, " << rot_err
            << " rad (moved " << (want.pos - c0.pos).norm() * 1e3 << " mm, "
            << kin::rotation_error(want.rot, c0.rot).norm() << " rad)\n";
  // Tolerances: position servos sag under gravity (~1 cm on the AV arm at this pose without
  // help); the IK stage's integral action on the measured camera takes it out to well under a
  // millimetre (measured 0.1 mm), so 5 mm. Orientation: the DLS IK stops iterating within its
  // 0.01 rad tolerance (measured 0.012 with the sag), so 0.02 rad.
  EXPECT_LT(pos_err, 0.005);
  EXPECT_LT(rot_err, 0.02);
}

TEST(Teleop, TheRealRobotsGainFollowsAHeadAsTheSimulationsDoes) {
  // The paper drove the real AV arm with DLS gains 0.3 (simulation: 0.9). With ten DLS
  // iterations a tick, 0.3 still closes 97 % of a tick's error (1 - 0.7^10), so a head turning
  // at a person's pace is followed the same: steps within 5 %, the camera arrives either way.
  const auto dir = scratch("gain");
  const auto messages = trace(
      3.0, 1000.0 / 72,
      [](double t, tp::Message&) {
        return head_pose(0.3 * std::clamp((t - 0.5) / 0.3, 0.0, 1.0), 0, {0, 0, 0});
      },
      [](double t) { return press_a_then_b(t, 2.9); });
  app::write_teleop_trace((dir / "g.csv").string(), messages);
  std::vector<double> steps, final_yaw;
  for (double gain : {0.9, 0.3}) {
    app::RunConfig c = teleop_config(dir, (dir / "g.csv").string());
    c.ik.av_gain = gain;
    c.record.episode = (dir / ("g" + std::to_string(gain) + ".hdf5")).string();
    const app::RunReport r = run(c);
    ASSERT_TRUE(r.ok) << r.why;
    const host::EpisodeReader e(r.episode_path);
    double worst = 0;
    for (std::int64_t k = 1; k < e.ticks(); ++k)
      worst = std::max(
          worst, (middle_row(e.action(), e.joints(), k) - middle_row(e.action(), e.joints(), k - 1))
                     .cwiseAbs()
                     .maxCoeff());
    steps.push_back(worst);
    const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
    const Eigen::Vector3d x =
        chain.fk(middle_row(e.qpos(), e.joints(), e.ticks() - 1), chain.ee_frame()).rot.col(0);
    const Eigen::Vector3d x0 = camera_at_home().rot.col(0);
    final_yaw.push_back(std::atan2(x.y(), x.x()) - std::atan2(x0.y(), x0.x()));
  }
  EXPECT_NEAR(steps[1], steps[0], 0.05 * steps[0]);
  EXPECT_GT(steps[0], 0.02);  // it did turn: ~0.04 rad a tick
  EXPECT_NEAR(final_yaw[0], 0.3, 0.02);
  EXPECT_NEAR(final_yaw[1], 0.3, 0.02);
}

// The largest step of the AV arm's command between consecutive recorded ticks in [from, to).
double largest_step(const host::EpisodeReader& e, std::int64_t from, std::int64_t to) {
  double worst = 0;
  for (std::int64_t k = std::max<std::int64_t>(from, 1); k < std::min(to, e.ticks()); ++k)
    worst = std::max(
        worst, (middle_row(e.action(), e.joints(), k) - middle_row(e.action(), e.joints(), k - 1))
                   .cwiseAbs()
                   .maxCoeff());
  return worst;
}

TEST(Teleop, StartNeedsTheHeadLevelWithTheCameraAndButtonA) {
  const auto dir = scratch("start");
  // A at 0.2 s with the head pitched 0.4 rad off the camera's tilt: refused. Level by 0.6 s,
  // A again at 0.8 s: the episode starts there. B at 1.6 s.
  const auto messages = trace(
      2.0, 10.0,
      [](double t, tp::Message&) {
        return head_pose(0, t < 0.5 ? 0.4 : 0.0, {0, 0, 0});
      },
      [](double t) {
        return (t >= 0.2 && t < 0.3) || (t >= 0.8 && t < 0.9) ? tp::kButtonA
               : t >= 1.6                                     ? tp::kButtonB
                                                              : 0u;
      });
  app::write_teleop_trace((dir / "t.csv").string(), messages);
  const app::RunReport r = run(teleop_config(dir, (dir / "t.csv").string()));
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_EQ(r.json["teleop"]["phase"], "saved");
  // 25 Hz: 0.8 s is tick 20; 1.6 s tick 40, where it stops (not recorded).
  EXPECT_EQ(r.json["teleop"]["first_recorded_tick"], 20);
  EXPECT_EQ(r.recorded_ticks, 20);
  EXPECT_EQ(r.json["teleop"]["starts_refused"], 1) << "the A at 0.2 s, head not level";
}

TEST(Teleop, APressInAnyMessageOfATickIsTakenNotOnlyInTheNewest) {
  // A page at 100 Hz against the 25 Hz loop: four messages a tick. A is held in exactly one
  // message (each of the four positions in turn), B likewise later: each press starts or stops.
  for (int position = 0; position < 4; ++position) {
    const auto dir = scratch("press_" + std::to_string(position));
    auto messages = trace(
        2.0, 10.0,
        [](double, tp::Message&) {
          return head_pose(0, 0, {0, 0, 0});
        },
        [](double) { return 0u; });
    // Tick 10 takes the messages that arrived in (0.36 s, 0.40 s]: rows 37..40.
    messages[static_cast<std::size_t>(37 + position)].message.buttons = tp::kButtonA;
    messages[static_cast<std::size_t>(117 + position)].message.buttons = tp::kButtonB;
    app::write_teleop_trace((dir / "p.csv").string(), messages);
    const app::RunReport r = run(teleop_config(dir, (dir / "p.csv").string()));
    ASSERT_TRUE(r.ok) << r.why;
    EXPECT_EQ(r.json["teleop"]["phase"], "saved") << "position " << position;
    EXPECT_EQ(r.json["teleop"]["first_recorded_tick"], 10) << "position " << position;
    EXPECT_EQ(r.recorded_ticks, 20) << "position " << position;
  }
}

TEST(Teleop, ButtonYThrowsTheEpisodeAwayAndATraceWithoutAStartRecordsNothing) {
  const auto dir = scratch("discard");
  const auto level = [](double, tp::Message&) { return head_pose(0, 0, {0, 0, 0}); };
  app::write_teleop_trace(
      (dir / "y.csv").string(), trace(1.0, 10.0, level, [](double t) {
        return t >= 0.2 && t < 0.3 ? tp::kButtonA : t >= 0.6 ? tp::kButtonY : 0u;
      }));
  const app::RunReport y = run(teleop_config(dir, (dir / "y.csv").string()));
  EXPECT_EQ(y.json["teleop"]["phase"], "discarded");
  EXPECT_TRUE(y.episode_path.empty());
  EXPECT_FALSE(fs::exists(dir / "episode.hdf5"));
  EXPECT_FALSE(fs::exists(dir / "episode.hdf5.partial"));
  app::write_teleop_trace((dir / "none.csv").string(),
                          trace(0.5, 10.0, level, [](double) { return 0u; }));
  const app::RunReport none = run(teleop_config(dir, (dir / "none.csv").string()));
  EXPECT_EQ(none.json["teleop"]["phase"], "waiting");  // the trace ended before a start
  EXPECT_FALSE(fs::exists(dir / "episode.hdf5"));
}

TEST(Teleop, ReleasingTheClutchHoldsAndReengagingDoesNotJump) {
  const auto dir = scratch("clutch");
  // Engaged (grip held) 0.3-1.0 s while the head turns 0.2 rad; released 1.0-1.8 s while it
  // turns 0.5 rad more (the camera must hold); engaged again from 1.8 s: no jump, and turning
  // on by 0.2 rad turns the camera by 0.2 rad from where it held.
  const auto messages = trace(
      3.0, 10.0,
      [](double t, tp::Message& m) {
        m.grip = {(t < 1.0 || t >= 1.8) ? 1.0 : 0.0, 0.0};
        const double yaw = t < 1.0   ? 0.2 * std::clamp(t - 0.3, 0.0, 0.7) / 0.7
                           : t < 1.8 ? 0.2 + 0.5 * (t - 1.0) / 0.8
                                     : 0.7 + 0.2 * std::clamp(t - 1.9, 0.0, 0.5) / 0.5;
        return head_pose(yaw, 0, {0, 0, 0});
      },
      [](double t) {
        return (t >= 0.1 && t < 0.2 ? tp::kButtonA : 0u) | (t >= 2.9 ? tp::kButtonB : 0u);
      });
  app::write_teleop_trace((dir / "c.csv").string(), messages);
  app::RunConfig c = teleop_config(dir, (dir / "c.csv").string());
  c.controller.teleop.head_clutch = host::teleop::HeadClutch::kGrip;
  const app::RunReport r = run(c);
  ASSERT_TRUE(r.ok) << r.why;
  const host::EpisodeReader e(r.episode_path);
  const std::int64_t first = r.json["teleop"]["first_recorded_tick"];
  // Ticks of the episode: released at 1.0 s (tick 25), engaged again at 1.8 s (tick 45).
  const std::int64_t released = 25 - first, engaged = 45 - first;
  // Held while released (the command does not follow the head's 0.5 rad).
  EXPECT_LT(largest_step(e, released + 1, engaged), 1e-9);
  // No jump at re-engagement (a head 0.5 rad from where the mapping was anchored would jump the
  // waist by about that much): the steps there are as small as when it was still.
  EXPECT_LT(largest_step(e, engaged, engaged + 3), 0.01);
  EXPECT_GE(r.json["teleop"]["reanchors"].get<int>(), 2);
  // Then it follows again: the camera turns on about gravity by about the head's last 0.2 rad.
  const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
  const auto heading = [&](std::int64_t k) {
    const Eigen::Vector3d x =
        chain.fk(middle_row(e.qpos(), e.joints(), k), chain.ee_frame()).rot.col(0);
    return std::atan2(x.y(), x.x());
  };
  EXPECT_NEAR(heading(e.ticks() - 1) - heading(engaged), 0.2, 0.03);
}

TEST(Teleop, StaleNanOutOfOrderAndJumpingInputIsHeldAndCounted) {
  const auto dir = scratch("bad");
  auto messages = trace(
      3.0, 10.0,
      [](double t, tp::Message&) {
        return head_pose(0.1 * t, 0, {0, 0, 0});
      },
      [](double t) {
        return (t >= 0.1 && t < 0.2 ? tp::kButtonA : 0u) | (t >= 2.9 ? tp::kButtonB : 0u);
      });
  // At 1.0 s a NaN; at 1.1 s an old message again (seq and stamp of 0.5 s); at 1.2 s a head 2 m
  // away; then 0.5 s of silence (stale: held), then on.
  auto at = [&](double t) -> tp::Message& {
    return messages[static_cast<std::size_t>(t * 100)].message;
  };
  at(1.0).head.position[1] = std::nan("");
  at(1.1) = messages[50].message;
  at(1.2).head.position[0] += 2.0;
  messages.erase(messages.begin() + 150, messages.begin() + 200);
  app::write_teleop_trace((dir / "b.csv").string(), messages);
  const app::RunReport r = run(teleop_config(dir, (dir / "b.csv").string()));
  ASSERT_TRUE(r.ok) << r.why;
  const auto& t = r.json["teleop"];
  EXPECT_EQ(t["rejected"]["non_finite"], 1);
  EXPECT_EQ(t["rejected"]["out_of_order"], 1);
  EXPECT_EQ(t["rejected"]["jump"], 1);
  // 0.5 s without input, held from 200 ms on: about 7 ticks of 40 ms.
  EXPECT_GE(t["stale_ticks"].get<int>(), 6);
  EXPECT_LE(t["stale_ticks"].get<int>(), 9);
  EXPECT_EQ(t["phase"], "saved");
  // After the silence the camera went back to the head (anchor kept), once.
  EXPECT_EQ(t["head_catchups"], 1);
  // Nothing of it reached the arm: the command never stepped more than that catch-up (0.5 rad/s,
  // 0.02 rad a tick) on top of the head's slow turn (0.004 rad a tick).
  const host::EpisodeReader e(r.episode_path);
  EXPECT_LT(largest_step(e, 0, e.ticks()), 0.02 + 0.004 + 0.002);
}

// The largest step per tick of the right follower's six arm joints (columns 7..12).
double largest_right_step(const host::EpisodeReader& e) {
  double worst = 0;
  const auto& q = e.action();
  for (std::int64_t k = 1; k < e.ticks(); ++k)
    for (int j = 7; j < 13; ++j)
      worst = std::max(worst, std::abs(q[static_cast<std::size_t>(k * e.joints() + j)] -
                                       q[static_cast<std::size_t>((k - 1) * e.joints() + j)]));
  return worst;
}

TEST(Teleop, APageClockJumpOrAFastHandNeverMovesAnArmFasterThanItsEnvelope) {
  const auto dir = scratch("clock");
  // The right controller held (grip) from 0.3 s, drifting slowly; at 1.5 s one message whose
  // stamp jumps 10 s ahead carries the hand 0.4 m away (a page's clock stepping, a headset
  // waking up). From 2.0 s the hand really moves fast: 0.3 m in 0.1 s (3 m/s, which the gate
  // lets through as a person's speed).
  auto hand_x = [](double t) { return t < 2.0 ? 0.01 * t : 0.02 + std::min(0.3, 3.0 * (t - 2.0)); };
  auto messages = trace(
      3.5, 10.0,
      [&](double t, tp::Message& m) {
        m.tracked = tp::kHeadTracked | tp::kRightTracked;
        m.right.position = {hand_x(t), 1.1, -0.35};
        m.grip = {0.0, t >= 0.3 ? 1.0 : 0.0};
        return head_pose(0, 0, {0, 0, 0});
      },
      [](double t) { return press_a_then_b(t, 3.4); });
  auto& forged = messages[150].message;
  forged.stamp_ms += 10'000;
  forged.right.position[0] += 0.4;
  app::write_teleop_trace((dir / "c.csv").string(), messages);
  auto c = teleop_config(dir, (dir / "c.csv").string());
  c.controller.teleop.hands = host::teleop::Hands::kControllers;
  const app::RunReport r = run(c);
  ASSERT_TRUE(r.ok) << r.why;
  // The host's clock says 10 ms passed: the forged message is a jump, turned away.
  EXPECT_EQ(r.json["teleop"]["rejected"]["jump"], 1);
  EXPECT_EQ(r.json["teleop"]["rejected"]["out_of_order"], 0);  // the stamp going back is fine
  const host::EpisodeReader e(r.episode_path);
  // The fast hand was followed, no joint faster than the envelope (pi rad/s: 0.126 rad a tick).
  const double bound = protocol::motion_limits("waist").velocity * 0.04 + 1e-9;
  EXPECT_LE(largest_right_step(e), bound);
  const auto& q = e.action();
  double moved = 0;
  for (int j = 7; j < 13; ++j)
    moved = std::max(moved, std::abs(q[static_cast<std::size_t>((e.ticks() - 1) * e.joints() + j)] -
                                     q[static_cast<std::size_t>(j)]));
  EXPECT_GT(moved, 0.2) << "the hand's 0.3 m moved the arm";
}

TEST(Teleop, AGapInTheInputDoesNotLeaveTheCameraTurnedAwayFromTheHead) {
  const auto dir = scratch("gap");
  // The head turns 0.4 rad over 2 s; from 1.0 s to 1.4 s no message arrives (a Wi-Fi hiccup:
  // stale after 200 ms, the arm holds). The camera must end turned by the head's 0.4 rad, not by
  // 0.4 less what the head turned while the input was stale (as a re-anchoring would leave it).
  auto messages = trace(
      3.5, 10.0,
      [](double t, tp::Message&) {
        return head_pose(0.4 * std::clamp(t - 0.3, 0.0, 2.0) / 2.0, 0, {0, 0, 0});
      },
      [](double t) {
        return (t >= 0.1 && t < 0.2 ? tp::kButtonA : 0u) | (t >= 3.4 ? tp::kButtonB : 0u);
      });
  messages.erase(messages.begin() + 100, messages.begin() + 140);
  app::write_teleop_trace((dir / "g.csv").string(), messages);
  const app::RunReport r = run(teleop_config(dir, (dir / "g.csv").string()));
  ASSERT_TRUE(r.ok) << r.why;
  const auto& t = r.json["teleop"];
  EXPECT_GE(t["stale_ticks"].get<int>(), 3) << "the gap was long enough to hold";
  EXPECT_EQ(t["head_catchups"], 1);
  EXPECT_EQ(t["reanchors"], 1) << "only the start anchors";
  const host::EpisodeReader e(r.episode_path);
  const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
  const auto heading = [&](std::int64_t k) {
    const Eigen::Vector3d x =
        chain.fk(middle_row(e.qpos(), e.joints(), k), chain.ee_frame()).rot.col(0);
    return std::atan2(x.y(), x.x());
  };
  EXPECT_NEAR(heading(e.ticks() - 1) - heading(0), 0.4, 0.03);
  // The catch-up is a slew, not a lurch: at most 0.5 rad/s (0.02 rad a tick) and the turn's own.
  EXPECT_LT(largest_step(e, 0, e.ticks()), 0.02 + 0.008 + 0.002);
}

TEST(Teleop, InputThatStopsForLongerThanTheStopBoundStopsTheEpisodeSafe) {
  const auto dir = scratch("lost");
  const auto messages = trace(
      1.0, 10.0,
      [](double, tp::Message&) {
        return head_pose(0, 0, {0, 0, 0});
      },
      [](double t) { return t >= 0.1 && t < 0.2 ? tp::kButtonA : 0u; });
  app::write_teleop_trace((dir / "l.csv").string(), messages);
  app::RunConfig c = teleop_config(dir, (dir / "l.csv").string());
  c.controller.teleop.stop_ms = 600;
  const app::RunReport r = run(c);
  EXPECT_EQ(r.json["teleop"]["phase"], "input lost");
  // The trace ends at 1.0 s; 600 ms later (tick 40) the episode stops; what ran is kept.
  EXPECT_NEAR(r.ticks, 41, 1);
  ASSERT_FALSE(r.episode_path.empty());
}

TEST(Teleop, AnEpisodesRecordedInputReplaysTheSameEpisodeBitForBit) {
  const auto dir = scratch("replay");
  auto messages = trace(
      2.5, 1000.0 / 90,
      [](double t, tp::Message&) {
        return head_pose(0.25 * std::sin(2.0 * t), 0.1 * std::sin(3.0 * t), {0.02 * t, 0, 0});
      },
      [](double t) { return press_a_then_b(t, 2.4); });
  messages[100].message.head.orientation[0] = 3.0;  // one bad message: turned away both times
  app::write_teleop_trace((dir / "r.csv").string(), messages);
  app::RunConfig c = teleop_config(dir, (dir / "r.csv").string());
  c.cameras.render = true;
  c.cameras.width = 64;
  c.cameras.height = 48;
  const app::RunReport first = run(c);
  ASSERT_TRUE(first.ok) << first.why;
  c.controller.teleop.trace.clear();
  c.controller.teleop.inputs_from = first.episode_path;
  c.record.episode = (dir / "again.hdf5").string();
  const app::RunReport again = run(c);
  ASSERT_TRUE(again.ok) << again.why;
  const host::EpisodeReader a(first.episode_path), b(again.episode_path);
  ASSERT_EQ(a.ticks(), b.ticks());
  EXPECT_EQ(a.qpos(), b.qpos());
  EXPECT_EQ(a.action(), b.action());
  std::int64_t rows_a = 0, rows_b = 0;
  int cols = 0;
  EXPECT_EQ(a.matrix("teleop/messages", rows_a, cols), b.matrix("teleop/messages", rows_b, cols));
  // Every dataset (the six cameras too) hashes the same.
  const auto ca = a.verify_checksums(), cb = b.verify_checksums();
  EXPECT_EQ(ca.checked.size(), cb.checked.size());
  EXPECT_GE(ca.checked.size(), 10u);
  EXPECT_EQ(first.json["teleop"]["rejected"]["non_finite"], 1);
  EXPECT_EQ(again.json["teleop"]["rejected"]["non_finite"], 1);
}

TEST(Teleop, TwoRecordedOperatorEpisodesInARowEachReachTheFullStageAndTheSecondReplays) {
  const auto dir = scratch("operator");
  // An operator recorded from the demonstrator on seeds 1 and 2, one trace: head and both
  // controllers, every message through the gate, the mapping, the clutches and the IK stage.
  tp::TraceSource source(app::demonstrator_traces("peg_insertion", 1, 2));
  app::RunConfig c = app::demonstrator_teleop_config("peg_insertion", 1, "");
  c.record.episode = (dir / "episode_{n}.hdf5").string();
  std::vector<app::RunReport> reports;
  for (std::uint64_t seed : {1u, 2u}) {
    c.seed = seed;
    app::Session s(c, "test", nullptr, {}, &source);
    reports.push_back(s.run());
    source.rebase(source.next_arrival());  // the next episode starts at the next session's 0
  }
  EXPECT_TRUE(source.ended());
  for (const auto& r : reports) {
    ASSERT_TRUE(r.ok) << r.why;
    EXPECT_EQ(r.json["teleop"]["phase"], "saved");
    EXPECT_EQ(r.json["teleop"]["rejected"]["jump"], 0);
    EXPECT_EQ(r.stage, 4);
    EXPECT_EQ(r.max_stage, 4);
  }
  EXPECT_EQ(reports[1].episode_path, (dir / "episode_1.hdf5").string());
  // The second session's input log is on its own clock: replayed alone, the same episode.
  c.seed = 2;
  c.controller.teleop.inputs_from = reports[1].episode_path;
  c.record.episode = (dir / "again.hdf5").string();
  const app::RunReport again = run(c);
  ASSERT_TRUE(again.ok) << again.why;
  const host::EpisodeReader a(reports[1].episode_path), b(again.episode_path);
  EXPECT_EQ(a.qpos(), b.qpos());
  EXPECT_EQ(a.action(), b.action());
}

#ifdef AVALOHA_WITH_LEROBOT
// The same two operator episodes recorded straight into one LeRobot dataset (record.format
// lerobot): each appended as it ends, the joints bit for bit what the HDF5 recorder keeps of the
// same input, and each episode's input stream kept beside the dataset.
TEST(Teleop, OperatorEpisodesGoStraightIntoOneLeRobotDatasetAsTheHdf5RecorderKeepsThem) {
  app::register_lerobot_recording();
  const auto dir = scratch("operator_lerobot");
  std::vector<app::RunReport> h5, lr;
  for (const auto format : {app::RecordFormat::kHdf5, app::RecordFormat::kLeRobot}) {
    tp::TraceSource source(app::demonstrator_traces("peg_insertion", 1, 2));
    app::RunConfig c = app::demonstrator_teleop_config("peg_insertion", 1, "");
    c.record.format = format;
    c.record.episode = format == app::RecordFormat::kHdf5 ? (dir / "episode_{n}.hdf5").string()
                                                          : (dir / "lerobot").string();
    for (std::uint64_t seed : {1u, 2u}) {
      c.seed = seed;
      app::Session s(c, "test", nullptr, {}, &source);
      (format == app::RecordFormat::kHdf5 ? h5 : lr).push_back(s.run());
      source.rebase(source.next_arrival());
    }
  }
  ASSERT_EQ(lr.size(), 2u);
  const auto d = app::read_lerobot_dataset((dir / "lerobot").string());
  ASSERT_EQ(d.episodes, 2);
  for (int e = 0; e < 2; ++e) {
    ASSERT_TRUE(lr[static_cast<std::size_t>(e)].ok) << lr[static_cast<std::size_t>(e)].why;
    EXPECT_EQ(lr[static_cast<std::size_t>(e)].episode_path,
              (dir / "lerobot").string() + "#" + std::to_string(e));
    const host::EpisodeReader ref(h5[static_cast<std::size_t>(e)].episode_path);
    const auto got = app::read_lerobot_episode(d, e);
    ASSERT_EQ(got.length, ref.ticks());
    ASSERT_EQ(got.state.size(), ref.qpos().size());
    for (std::size_t i = 0; i < got.state.size(); ++i) {
      ASSERT_EQ(static_cast<float>(got.state[i]), static_cast<float>(ref.qpos()[i])) << i;
      ASSERT_EQ(static_cast<float>(got.action[i]), static_cast<float>(ref.action()[i])) << i;
    }
    const auto table = parquet::read_file((dir / "lerobot" / "avaloha" / "teleop" / "messages" /
                                           ("episode-00000" + std::to_string(e) + ".parquet"))
                                              .string());
    std::int64_t rows = 0;
    int cols = 0;
    (void)ref.matrix("teleop/messages", rows, cols);
    EXPECT_EQ(table.rows, rows);
    EXPECT_EQ(static_cast<int>(table.columns.size()), cols);
  }
}
#endif

#ifdef AVALOHA_FWSIM_EXE
// Waits (bounded) for the loop thread's published status to satisfy `ok`: woken by each tick.
template <class Pred>
bool wait_status(const tp::TeleopController& c, Pred ok) {
  return c.wait_status(ok, std::chrono::seconds(20));
}

// wait_status, and where it never comes, the run stopped and why it ended (a loop that stopped
// for safety, a start that failed), instead of a bare false and an abort.
template <class Pred>
::testing::AssertionResult running_until(tp::TeleopController& t, std::thread& loop,
                                         const app::RunReport& r, Pred ok) {
  if (wait_status(t, ok)) return ::testing::AssertionSuccess();
  t.request_stop();
  if (loop.joinable()) loop.join();
  return ::testing::AssertionFailure()
         << "the run stalled or ended: " << r.why << " " << r.json.dump().substr(0, 2000);
}

// firmware-sim's servos alone, in real time, the leader arms played by it; recorded into `dir`.
app::RunConfig leaders_config(const fs::path& dir) {
  app::RunConfig c;
  c.backend = app::BackendKind::kHil;
  c.firmware_sim.physics = false;
  c.firmware_sim.executable = AVALOHA_FWSIM_EXE;
  c.controller.type = app::ControllerType::kTeleop;
  c.controller.teleop.hands = host::teleop::Hands::kLeaders;
  c.controller.teleop.head = false;
  c.record.episode = (dir / "episode.hdf5").string();
  c.out = (dir / "out").string();
  return c;
}

TEST(Teleop, LeaderArmsOnFirmwareSimDriveTheFollowersWithinOneEncoderTick) {
  const auto dir = scratch("leaders");
  app::Session s(leaders_config(dir), "test");
  tp::TeleopController& t = *s.teleop();
  app::RunReport r;
  std::thread loop([&] { r = s.run(); });
  auto& fw = *s.backend().fwsim;
  // The grippers start open (0 rad is 20 % of the leaders' range): squeeze both (below 10 %).
  ASSERT_TRUE(running_until(t, loop, r, [](const tp::Status& st) { return st.start_ready; }));
  fw.command("hand master_left 9 1930");
  fw.command("hand master_right 9 1930");
  ASSERT_TRUE(running_until(
      t, loop, r, [](const tp::Status& st) { return st.phase == tp::Phase::kRecording; }));
  // A recorded operator moves the leaders (firmware-sim plays the trace on its own clock):
  // waist, forearm roll, wrist, wrist rotate, and opens a gripper, in steps over 0.3 s.
  {
    std::ofstream trace(dir / "hands.txt");
    trace << "# t_ms BUS ID TICKS\n";
    for (int k = 1; k <= 4; ++k) {
      const int ms = 75 * k;
      trace << ms << " master_left 1 " << 2048 + 50 * k << "\n"
            << ms << " master_left 6 " << 2048 - 25 * k << "\n"
            << ms << " master_left 7 " << 2048 + 75 * k << "\n"
            << ms << " master_right 1 " << 2048 - 50 * k << "\n"
            << ms << " master_right 8 " << 2048 + 25 * k << "\n"
            << ms << " master_right 9 " << 1930 + 92 * k << "\n";
    }
  }
  // `wait`: firmware-sim answers once the last move is played; then 50 ticks (1 s at 50 Hz).
  const std::string played =
      fw.command("play " + (dir / "hands.txt").string() + " wait", std::chrono::seconds(20));
  ASSERT_EQ(played.rfind("ok played 24", 0), 0u) << played;
  ASSERT_EQ(nlohmann::json::parse(fw.command("status"))["play"]["pending"], 0);
  const auto moved = t.latest_status().tick;
  ASSERT_TRUE(
      running_until(t, loop, r, [&](const tp::Status& st) { return st.tick >= moved + 50; }));
  // The leaders stayed limp. Their grippers are XL430s, which have no current-based position
  // mode (the original's yaml asks for it; dynamixel_facts.md 3.2): position mode (3).
  const auto st = nlohmann::json::parse(fw.command("status"));
  int leader_servos = 0;
  for (const auto& bus : st["status"])
    if (bus["name"].get<std::string>().rfind("master_", 0) == 0)
      for (const auto& servo : bus["servos"]) {
        ++leader_servos;
        EXPECT_FALSE(servo["torque"].get<bool>()) << bus["name"] << " " << servo["id"];
        if (servo["id"] == 9) {
          EXPECT_EQ(servo["mode"], 3);
        }
      }
  EXPECT_EQ(leader_servos, 18);
  t.request_stop();
  loop.join();
  ASSERT_TRUE(r.ok) << r.why;
  ASSERT_EQ(r.json["teleop"]["phase"], "saved");
  const host::EpisodeReader e(r.episode_path);
  ASSERT_EQ(e.joints(), 21);  // the robot's joints; the leaders' are the action
  const std::int64_t last = e.ticks() - 1;
  const double tick = 2 * M_PI / 4096;
  for (int j = 0; j < 14; ++j) {
    const double q = e.qpos()[static_cast<std::size_t>(last * 21 + j)];
    const double a = e.action()[static_cast<std::size_t>(last * 21 + j)];
    // Joints: one encoder tick (float32 storage adds ~1e-7); grippers are normalised, where a
    // tick is 1/54 of the follower's range.
    EXPECT_NEAR(q, a, (j % 7 == 6 ? 1.0 / 54 : tick) + 1e-6) << "joint " << j;
  }
  // The copy moved them: the left waist by 200 ticks, the right gripper opened.
  EXPECT_NEAR(e.action()[static_cast<std::size_t>(last * 21 + 0)], 200 * tick, 1e-6);
  EXPECT_GT(e.action()[static_cast<std::size_t>(last * 21 + 13)], 0.5);
}
// Shared control with the leader arms (issue 32): the driver commands; the leader's squeeze asks
// for its arm, which then holds where the driver left it while the status shows how far the
// leader is from it, and is the operator's once the leader is within the sync bound; a key (here
// the API a pedal calls) hands it back.
TEST(Teleop, ALeaderTakesItsArmOnlyOnceWithItsFollowerAndTheOffsetIsShownMeanwhile) {
  const auto dir = scratch("leader_takeover");
  app::RunConfig c = leaders_config(dir);
  c.controller.type = app::ControllerType::kHold;  // the driver: holds its start pose
  c.controller.shared = true;
  c.ticks = 1000000;  // ended below
  app::Session s(c, "test");
  tp::TeleopController& t = *s.teleop();
  app::RunReport r;
  std::thread loop([&] { r = s.run(); });
  auto& fw = *s.backend().fwsim;
  const double tick = 2 * M_PI / 4096;
  ASSERT_TRUE(running_until(t, loop, r, [](const tp::Status& st) {
    return st.phase == tp::Phase::kRecording && st.tick > 5;
  }));
  // The left leader's waist 400 ticks (0.61 rad, past the 0.3 rad bound) off, then squeezed.
  fw.command("hand master_left 1 2448");
  fw.command("hand master_left 9 1930");
  ASSERT_TRUE(running_until(t, loop, r, [](const tp::Status& st) { return st.hand_pending[0]; }));
  tp::Status st = t.latest_status();
  EXPECT_TRUE(st.hand_engaged[0]) << "held for the operator while pending";
  EXPECT_NEAR(st.leader_offset_rad[0], 400 * tick, 2 * tick);
  EXPECT_EQ(st.leader_offset_joint[0], 0) << "the waist";
  EXPECT_EQ(app::teleop_status_json(st)["shared"]["left"], "pending");
  EXPECT_FALSE(st.hand_engaged[1]) << "the other arm stays the driver's";
  // Still pending a second later: the follower did not follow the far leader.
  const auto pending_at = st.tick;
  ASSERT_TRUE(
      running_until(t, loop, r, [&](const tp::Status& x) { return x.tick >= pending_at + 50; }));
  EXPECT_TRUE(t.latest_status().hand_pending[0]);
  // The leader brought to 50 ticks of it: the operator's, and the copy moves it from there.
  fw.command("hand master_left 1 2098");
  ASSERT_TRUE(running_until(
      t, loop, r, [](const tp::Status& x) { return x.hand_engaged[0] && !x.hand_pending[0]; }));
  fw.command("hand master_left 1 2148");
  const auto engaged_at = t.latest_status().tick;
  ASSERT_TRUE(
      running_until(t, loop, r, [&](const tp::Status& x) { return x.tick >= engaged_at + 50; }));
  // The right arm by the key alone (the leader is with it already): at once.
  t.request_take(1);
  ASSERT_TRUE(running_until(t, loop, r, [](const tp::Status& x) { return x.hand_engaged[1]; }));
  EXPECT_FALSE(t.latest_status().hand_pending[1]);
  // Both handed back by the key: the driver again, holding where the operator left them.
  t.request_give(0);
  t.request_give(1);
  ASSERT_TRUE(running_until(
      t, loop, r, [](const tp::Status& x) { return !x.hand_engaged[0] && !x.hand_engaged[1]; }));
  const auto back_at = t.latest_status().tick;
  ASSERT_TRUE(
      running_until(t, loop, r, [&](const tp::Status& x) { return x.tick >= back_at + 25; }));
  t.request_stop();
  loop.join();
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_EQ(r.json["shared"]["takeovers"], 2);
  EXPECT_EQ(r.json["shared"]["handbacks"], 2);
  const host::EpisodeReader e(r.episode_path);
  const std::int64_t n = e.ticks();
  std::int64_t rows = 0;
  int cols = 0;
  const auto who = e.matrix("observations/intervention", rows, cols);
  ASSERT_EQ(rows, n);
  double waist_max = -1;
  bool far_copied = false;
  for (std::int64_t k = 0; k < n; ++k) {
    const double waist = e.qpos()[static_cast<std::size_t>(k * 21)];
    waist_max = std::max(waist_max, waist);
    // The far leader (400 ticks) was never copied: the follower never went past 100 ticks.
    far_copied = far_copied || waist > 110 * tick;
  }
  EXPECT_FALSE(far_copied) << "the follower followed a leader out of sync";
  EXPECT_NEAR(waist_max, 100 * tick, 2 * tick) << "the copy after the takeover";
  // The last row: the driver holds the operator's last target.
  EXPECT_NEAR(e.qpos()[static_cast<std::size_t>((n - 1) * 21)], 100 * tick, 2 * tick);
  EXPECT_EQ(who[static_cast<std::size_t>((n - 1) * cols)], 0.0) << "handed back";
  std::int64_t left = 0;
  for (std::int64_t k = 0; k < n; ++k)
    left += who[static_cast<std::size_t>(k * cols)] > 0.5;
  EXPECT_GT(left, 100) << "pending and operated ticks are the operator's";
}

TEST(Teleop, OnTheDxlBackendLeadersAreReadOnlyArmsAfterTheRobotsAndAreNotRecorded) {
  const auto dir = scratch("dxl");
  const std::string links = (dir / "links").string();
  fs::create_directories(links);
  // firmware-sim stands in for the five buses of the real robot, behind their udev-style links.
  auto p = app::FirmwareSimProcess::start(
      AVALOHA_FWSIM_EXE,
      {"--bus", "puppet_left=vx300s", "--bus", "puppet_right=vx300s", "--bus", "puppet_middle=av7",
       "--bus", "master_left=wx250s", "--bus", "master_right=wx250s", "--link-dir", links});
  ASSERT_TRUE(p) << p.error();
  app::FirmwareSimProcess fw = std::move(p.value());
  nlohmann::json arms = nlohmann::json::array();
  // Listed leaders first: the session still puts the robot's arms first.
  for (const char* a : {"leader_right", "left", "leader_left", "middle", "right"}) {
    const auto* d = protocol::find_arm(a);
    arms.push_back({{"name", a}, {"port", links + "/ttyDXL_" + std::string(d->bus)}});
  }
  nlohmann::json j = {{"backend", "dxl"},
                      {"period_ms", 20},
                      {"bus_margin_ms", 20},
                      {"controller",
                       {{"type", "teleop"},
                        {"teleop", {{"hands", "leaders"}, {"head", false}, {"episode_s", 0.4}}}}},
                      {"arms", arms},
                      {"record", {{"episode", (dir / "episode.hdf5").string()}}},
                      {"out", (dir / "out").string()}};
  // A leader told to be commanded is refused by name: torque on would fight the operator.
  nlohmann::json bad = j;
  bad["arms"][0]["commanded"] = true;
  try {
    app::RunConfig::from_json(bad, "cfg");
    ADD_FAILURE() << "a commanded leader was taken";
  } catch (const app::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("arms[0]: leader_right is a leader arm, read only"),
              std::string::npos)
        << e.what();
  }
  app::Session s(app::RunConfig::from_json(j, "cfg"), "test");
  std::vector<std::string> names;
  for (hal::Arm* a : s.backend().arms)
    names.emplace_back(a->name());
  EXPECT_EQ(names,
            (std::vector<std::string>{"left", "middle", "right", "leader_right", "leader_left"}));
  tp::TeleopController& t = *s.teleop();
  app::RunReport r;
  std::thread loop([&] { r = s.run(); });
  ASSERT_TRUE(wait_status(t, [](const tp::Status& st) { return st.start_ready; }));
  t.request_start();  // a key or a pedal, as the original's
  loop.join();        // episode_s: 0.4 s, then saved
  ASSERT_TRUE(r.ok) << r.why;
  EXPECT_EQ(r.json["teleop"]["phase"], "saved");
  const host::EpisodeReader e(r.episode_path);
  EXPECT_EQ(e.joints(), 21);
  EXPECT_EQ(e.ticks(), 20);
}
#endif

}  // namespace
}  // namespace avaloha::testing
