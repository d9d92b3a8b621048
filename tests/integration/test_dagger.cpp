// DAgger in simulation through the session (controller.dagger): a driver that makes no progress
// (the hold controller, so that every takeover is the rule's) and the task's demonstrator taking
// the robot over on a stall, handing back once the stage is one up, until the task is done; the
// episode says who commanded each tick and what the driver proposed, and runs bit for bit again.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "app/run_config.hpp"
#include "app/session.hpp"
#include "host/episode_reader.hpp"
#include "protocol/robot_description.hpp"
#include "support/same_episode.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;

app::RunConfig dagger_config(const fs::path& dir, const std::string& task) {
  app::RunConfig c;
  c.backend = app::BackendKind::kSim;
  c.task = task;
  c.seed = 3;
  c.ticks = 3000;  // 120 s at 25 Hz: a takeover a stage, each with its release
  c.controller.type = app::ControllerType::kHold;
  c.controller.tail_s = 1.0;
  c.controller.dagger = app::DaggerConfig{1.0, 0.5};
  c.record.episode = (dir / "episode.hdf5").string();
  c.record.all_qpos = true;
  c.out = (dir / "out").string();
  return c;
}

double at(const std::vector<double>& m, int cols, std::int64_t row, int col) {
  return m[static_cast<std::size_t>(row * cols + col)];
}

TEST(Dagger, TheDemonstratorTakesOverAStalledDriverAndHandsBackUntilTheTaskIsDone) {
  const auto dir = scratch("dagger");
  const app::RunConfig c = dagger_config(dir, "peg_insertion");
  app::Session s(c, "test");
  const app::RunReport r = s.run();
  ASSERT_TRUE(r.ok) << r.why << r.episode_error;
  EXPECT_EQ(r.stage, r.max_stage) << "the task is done";
  EXPECT_EQ(r.stop, host::StopReason::kControllerFinished) << "done and held for a second";
  const auto& d = r.json["dagger"];
  std::cout << "dagger report: " << d.dump() << "\n";
  EXPECT_EQ(d["driver"], "hold");
  // The hold driver never gains a stage: every takeover is a stall, and each hand-back comes
  // one stage further, so the task takes one takeover a stage at most.
  EXPECT_GE(d["takeovers"].get<int>(), 1);
  EXPECT_GE(d["stalls"].get<int>(), 1);
  EXPECT_LE(d["takeovers"].get<int>(), r.max_stage);
  EXPECT_GE(d["handbacks"].get<int>(), d["takeovers"].get<int>() - 1);

  const host::EpisodeReader e(r.episode_path);
  std::int64_t rows = 0;
  int who_cols = 0, prop_cols = 0;
  const auto who = e.matrix("observations/intervention", rows, who_cols);
  ASSERT_EQ(rows, e.ticks());
  ASSERT_EQ(who_cols, 3) << "left, right, AV: the demonstrator takes the whole robot";
  const auto proposal = e.matrix("policy_action", rows, prop_cols);
  ASSERT_EQ(prop_cols, 21);
  const int n = e.joints();
  ASSERT_EQ(n, 21);
  // The first second is the driver's (the stall bound); then the blocks of demonstrator ticks
  // number the takeovers, and add up to its ticks.
  std::int64_t expert = 0;
  int blocks = 0;
  for (std::int64_t t = 0; t < rows; ++t) {
    const double w = at(who, 3, t, 0);
    EXPECT_EQ(at(who, 3, t, 1), w) << t;
    EXPECT_EQ(at(who, 3, t, 2), w) << t;
    if (t < 24) {
      EXPECT_EQ(w, 0.0) << "a stall needs a second, tick " << t;
    }
    expert += w == 1.0;
    blocks += w == 1.0 && (t == 0 || at(who, 3, t - 1, 0) == 0.0);
  }
  EXPECT_EQ(expert, d["expert_ticks"].get<std::int64_t>());
  EXPECT_EQ(blocks, d["takeovers"].get<int>());
  // At a hand-back the driver proposes exactly what the demonstrator last commanded, the grip's
  // squeeze included: no jump. What was moving is braked by the safety envelope, within
  // v^2 / 2a and one tick at v of the proposal (the camera turns at up to 3 rad/s); from a second
  // on the command is the proposal. The proposal is recorded under the demonstrator too: what the
  // policy would have done, beside the demonstrator's command that DAgger learns from.
  const auto names = e.text_list_attribute("joint_names");
  const double dt = 0.04;
  int handbacks_seen = 0;
  std::vector<double> stop(static_cast<std::size_t>(n), 0.0);
  std::int64_t since = -1;
  for (std::int64_t t = 2; t < rows; ++t) {
    if (at(who, 3, t, 0) != 0.0) continue;
    if (at(who, 3, t - 1, 0) == 1.0) {
      ++handbacks_seen;
      since = t;
      for (int j = 0; j < n; ++j) {
        EXPECT_NEAR(at(proposal, 21, t, j), at(e.action(), n, t - 1, j), 1e-6)
            << "hand-back at tick " << t << ", " << names[static_cast<std::size_t>(j)];
        const auto& name = names[static_cast<std::size_t>(j)];
        const double v = std::abs(at(e.action(), n, t - 1, j) - at(e.action(), n, t - 2, j)) / dt;
        stop[static_cast<std::size_t>(j)] =
            v * v / (2 * protocol::motion_limits(name.substr(name.find('_') + 1)).acceleration) +
            v * dt;
      }
    }
    if (since < 0) continue;  // the first second: the driver's own start
    for (int j = 0; j < n; ++j) {
      const double off = std::abs(at(e.action(), n, t, j) - at(proposal, 21, t, j));
      if (t - since >= 25) {
        ASSERT_LE(off, 1e-6) << "tick " << t << ", " << names[static_cast<std::size_t>(j)];
      } else {
        ASSERT_LE(off, stop[static_cast<std::size_t>(j)] + 1e-6)
            << "tick " << t << ", " << names[static_cast<std::size_t>(j)] << ", braking";
      }
    }
  }
  EXPECT_EQ(handbacks_seen, d["handbacks"].get<int>());
  EXPECT_EQ(e.number_attribute("dagger_takeovers", -1), d["takeovers"].get<double>());
  EXPECT_EQ(e.number_attribute("success", -1), 1.0);
}

TEST(Dagger, ADaggerEpisodeRunsBitForBitAgainWithTheSameSeed) {
  const auto dir = scratch("dagger_again");
  app::RunConfig c = dagger_config(dir, "slot_insertion");
  c.ticks = 400;  // a takeover and its first moves are enough to differ if anything drifts
  app::RunReport first;
  {
    app::Session s(c, "test");
    first = s.run();
  }
  ASSERT_TRUE(first.ok) << first.why;
  EXPECT_GE(first.json["dagger"]["takeovers"].get<int>(), 1);
  c.record.episode = (dir / "again.hdf5").string();
  app::Session s(c, "test");
  const app::RunReport again = s.run();
  ASSERT_TRUE(again.ok) << again.why;
  expect_same_episode(first.episode_path, again.episode_path,
                      {"observations/intervention", "policy_action"});
}

TEST(Dagger, ADaggerConfigOffTheSimulationOrWithAnOperatorIsRefusedByName) {
  const auto parse = [](nlohmann::json j) {
    try {
      app::RunConfig::from_json(j, "cfg");
    } catch (const app::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const nlohmann::json ok = {
      {"backend", "sim"},
      {"ticks", 100},
      {"controller", {{"type", "hold"}, {"dagger", {{"stall_s", 2.0}, {"lost_s", 0.25}}}}}};
  EXPECT_EQ(parse(ok), "");
  const app::RunConfig c = app::RunConfig::from_json(ok, "cfg");
  ASSERT_TRUE(c.controller.dagger);
  EXPECT_EQ(c.controller.dagger->stall_s, 2.0);
  EXPECT_EQ(app::RunConfig::from_json(c.to_json(), "again").controller.dagger->lost_s, 0.25);
  auto hil = ok;
  hil["backend"] = "hil";
  EXPECT_NE(parse(hil).find("controller.dagger"), std::string::npos) << parse(hil);
  auto teleop = ok;
  teleop["controller"]["type"] = "teleop";
  EXPECT_NE(parse(teleop).find("controller.dagger"), std::string::npos) << parse(teleop);
  auto bad = ok;
  bad["controller"]["dagger"]["stall_s"] = -1;
  EXPECT_NE(parse(bad).find("stall_s"), std::string::npos) << parse(bad);
  auto unknown = ok;
  unknown["controller"]["dagger"]["stal_s"] = 1;
  EXPECT_NE(parse(unknown).find("stal_s"), std::string::npos) << parse(unknown);
}

}  // namespace
}  // namespace avaloha::testing
