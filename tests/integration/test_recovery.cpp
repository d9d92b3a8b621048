// The demonstrator as an expert that takes over from any state: each task's scripted
// demonstration is disturbed mid-task (an object knocked aside, the grippers opened mid-carry,
// an arm pushed away), then the recovering demonstrator takes the robot from wherever it is and
// must finish the task. 24 states a task, drawn from a seeded generator and listed as they run.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "app/scripted_demo.hpp"
#include "app/session.hpp"
#include "sim/robot.hpp"
#include "sim/scripted.hpp"

namespace avaloha::testing {
namespace {

enum class Disturbance { kKnocked, kOpened, kPushed };
const char* name_of(Disturbance d) {
  switch (d) {
    case Disturbance::kKnocked:
      return "object knocked aside";
    case Disturbance::kOpened:
      return "grippers opened mid-carry";
    case Disturbance::kPushed:
      return "arm pushed away";
  }
  return "?";
}

struct State {
  std::uint64_t seed = 0;
  Disturbance kind = Disturbance::kKnocked;
  double at = 0.5;  // fraction of the demonstration's length
  int which = 0;    // the object knocked, or the arm pushed
  std::array<double, 3> offset{};
};

// The demonstration until `at`, the disturbance, then the recovering demonstrator.
class DisturbedThenRecovered final : public host::Controller {
 public:
  DisturbedThenRecovered(sim::World& world, double period_s, const State& s)
      : world_(world),
        period_s_(period_s),
        state_(s),
        demo_(world, period_s, 0.0),
        script_(demo_.make_controller()),
        expert_(world, period_s, 1.0) {
    at_s_ = s.at * demo_.plan().duration;
    // Knocking is one tick; the grippers stay open and the arm is held away this long.
    disturb_s_ = s.kind == Disturbance::kKnocked ? period_s : 0.6;
  }
  const char* name() const noexcept override { return "disturbed"; }
  void start(const host::TickInput& first) override { script_->start(first); }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    const double t = static_cast<double>(in.tick) * period_s_;
    if (t < at_s_) return script_->decide(in, out);
    if (t < at_s_ + disturb_s_) {
      script_->decide(in, out);
      disturb(out);
      return true;
    }
    if (!taken_) {
      expert_.start(in);
      taken_ = true;
      if (std::getenv("AVALOHA_RECOVERY_DEBUG")) {
        const auto hands = sim::hand_states(world_);
        std::cout << "  taken at tick " << in.tick << ": "
                  << (expert_.releasing() ? "release first" : "the plan goes on") << "; hands hold "
                  << hands[0].holds << " " << hands[1].holds << ", open " << hands[0].gripper << " "
                  << hands[1].gripper << "\n";
      }
    }
    const bool was = expert_.releasing();
    const bool r = expert_.decide(in, out);
    if (trace_every_ > 0 && in.tick % trace_every_ == 0) trace(in.tick, out);
    if (was && !expert_.releasing() && std::getenv("AVALOHA_RECOVERY_DEBUG")) {
      for (std::size_t i = 0; i < world_.object_count(); ++i) {
        const auto p = world_.object_pose(i);
        const double yaw = 2 * std::atan2(p.quat[3], p.quat[0]);
        std::cout << "  after the release: " << world_.object_name(i) << " at " << p.pos[0] << " "
                  << p.pos[1] << " " << p.pos[2] << " yaw " << yaw << " quat " << p.quat[0] << " "
                  << p.quat[1] << " " << p.quat[2] << " " << p.quat[3] << "\n";
      }
    }
    return r;
  }
  bool finished() const noexcept override { return taken_ && expert_.finished(); }

 private:
  void disturb(host::Command& out) noexcept {
    switch (state_.kind) {
      case Disturbance::kKnocked:
        if (!knocked_) {
          // What is inside goes with it: the ball in pour_test_tube's tube1.
          std::vector<std::size_t> moved = {static_cast<std::size_t>(state_.which)};
          if (world_.task().name == "pour_test_tube" && state_.which == 0) moved.push_back(1);
          for (const std::size_t i : moved) {
            sim::Pose p = world_.object_pose(i);
            p.pos[0] += state_.offset[0];
            p.pos[1] += state_.offset[1];
            world_.set_object_pose(i, p);
          }
          knocked_ = true;
        }
        break;
      case Disturbance::kOpened:
        for (int a : {0, 1})
          if (out.cartesian[a].kind == host::CartesianTarget::Kind::kPose)
            out.cartesian[a].gripper = 1.0;
        break;
      case Disturbance::kPushed: {
        auto& c = out.cartesian[static_cast<std::size_t>(state_.which)];
        for (int k = 0; k < 3; ++k)
          c.position[k] += state_.offset[k];
        break;
      }
    }
  }

  // AVALOHA_RECOVERY_TRACE=N: every N ticks after the takeover, the stage, what each hand holds,
  // the objects' poses, the hands' sites, grippers and pointing (site y), their targets, and what
  // the fingers touch.
  void trace(std::int64_t tick, const host::Command& out) const {
    const auto hands = sim::hand_states(world_);
    std::cout << "    t" << tick << " stage " << world_.stage() << " holds " << hands[0].holds
              << " " << hands[1].holds;
    for (std::size_t i = 0; i < world_.object_count(); ++i) {
      const auto p = world_.object_pose(i);
      std::cout << " | " << world_.object_name(i) << " " << p.pos[0] << " " << p.pos[1] << " "
                << p.pos[2] << " q " << p.quat[0] << " " << p.quat[1] << " " << p.quat[2] << " "
                << p.quat[3];
    }
    for (std::size_t a = 0; a < 2; ++a) {
      const auto& h = hands[a];
      const auto& q = h.quat;
      std::cout << (a == 0 ? " | L " : " R ") << h.pos[0] << " " << h.pos[1] << " " << h.pos[2]
                << " g " << h.gripper << " y " << 2 * (q[1] * q[2] - q[0] * q[3]) << " "
                << 1 - 2 * (q[1] * q[1] + q[3] * q[3]) << " " << 2 * (q[2] * q[3] + q[0] * q[1])
                << " target " << out.cartesian[a].position[0] << " " << out.cartesian[a].position[1]
                << " " << out.cartesian[a].position[2];
    }
    // What the fingers touch (a finger on the table holds the hand where it is).
    const mjModel* m = world_.model();
    const mjData* d = world_.data();
    std::set<std::string> touches;
    for (int i = 0; i < d->ncon; ++i) {
      const char* a = mj_id2name(m, mjOBJ_GEOM, d->contact[i].geom1);
      const char* b = mj_id2name(m, mjOBJ_GEOM, d->contact[i].geom2);
      const std::string sa = a ? a : "?", sb = b ? b : "?";
      if (sa.find("finger") != std::string::npos || sb.find("finger") != std::string::npos)
        touches.insert(sa + "/" + sb);
    }
    std::cout << " | touching";
    for (const auto& t : touches)
      std::cout << " " << t;
    std::cout << "\n";
  }

  sim::World& world_;
  double period_s_;
  State state_;
  app::ScriptedDemo demo_;
  std::unique_ptr<host::Controller> script_;
  app::RecoveringDemo expert_;
  double at_s_ = 0, disturb_s_ = 0;
  bool taken_ = false, knocked_ = false;
  int trace_every_ =
      std::getenv("AVALOHA_RECOVERY_TRACE") ? std::atoi(std::getenv("AVALOHA_RECOVERY_TRACE")) : 0;
};

std::vector<State> states_for(const std::string& task) {
  // One generator per task, seeded from its name: the same states on every run.
  std::seed_seq seq(task.begin(), task.end());
  std::mt19937_64 rng(seq);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<State> out;
  const char* more = std::getenv("AVALOHA_RECOVERY_SEEDS");  // more seeds than 8, to look into
  const std::uint64_t seeds = more ? std::max(8, std::atoi(more)) : 8;
  for (std::uint64_t seed = 1; seed <= seeds; ++seed)
    for (const Disturbance d :
         {Disturbance::kKnocked, Disturbance::kOpened, Disturbance::kPushed}) {
      State s;
      s.seed = seed;
      s.kind = d;
      s.at = 0.2 + 0.6 * u(rng);
      // The object knocked: one of the first two (pour_test_tube: a tube, with its contents;
      // its ball alone is no object one knocks), or the arm pushed.
      s.which = u(rng) < 0.5 ? 0 : 1;
      if (task == "pour_test_tube" && d == Disturbance::kKnocked && s.which == 1) s.which = 2;
      const double angle = 2 * M_PI * u(rng);
      const double r = d == Disturbance::kKnocked ? 0.03 + 0.03 * u(rng) : 0.05 + 0.07 * u(rng);
      s.offset = {r * std::cos(angle), r * std::sin(angle),
                  d == Disturbance::kPushed ? 0.05 + 0.05 * u(rng) : 0.0};
      out.push_back(s);
    }
  return out;
}

// The issue asks for 90 % of the states on every task, and every task is there now; pour test
// tube only just (2026-12-25: 23 of these 24, and 77 of the 96 states of seeds 1-32 with
// AVALOHA_RECOVERY_SEEDS=32: what fails is listed by the run, mostly a tube knocked over that
// would have to be stood up, and a ball that rolls off the table first). Each half's floor
// (below) is what it reaches now, less one, so that a change that loses states fails here.
// The states of seeds [first, last] (the generator draws all 24, so a half is the same states
// whichever half runs).
void recovers_from_disturbed_states(const std::string& task, std::uint64_t first,
                                    std::uint64_t last, int floor) {
  std::vector<State> states;
  const char* only = std::getenv("AVALOHA_RECOVERY_ONLY");  // "seed:kind" (0 1 2), one state
  // "first:last": these seeds instead of the half's (with AVALOHA_RECOVERY_SEEDS beyond 8).
  if (const char* range = std::getenv("AVALOHA_RECOVERY_RANGE")) {
    const std::string r = range;
    const auto colon = r.find(':');
    if (colon != std::string::npos) {
      first = std::stoull(r.substr(0, colon));
      last = std::stoull(r.substr(colon + 1));
    }
  }
  for (const State& s : states_for(task))
    if (s.seed >= first && s.seed <= last &&
        (!only || std::to_string(s.seed) + ":" + std::to_string(static_cast<int>(s.kind)) == only))
      states.push_back(s);
  int ok = 0;
  for (const State& s : states) {
    app::RunConfig c;
    c.backend = app::BackendKind::kSim;
    c.task = task;
    c.seed = s.seed;
    c.ticks = 3000;  // 120 s at 25 Hz: a release and a plan, tried up to three times
    app::Session session(
        c, "test", nullptr,
        [&](const app::ControllerContext& ctx,
            std::vector<std::shared_ptr<void>>&) -> std::unique_ptr<host::Controller> {
          return std::make_unique<DisturbedThenRecovered>(ctx.backend.sim->world(),
                                                          ctx.backend.period_s, s);
        });
    const app::RunReport r = session.run();
    const bool done = r.stop == host::StopReason::kControllerFinished && r.stage == r.max_stage;
    ok += done ? 1 : 0;
    std::cout << task << " seed " << s.seed << ", " << name_of(s.kind) << " at "
              << std::lround(s.at * 100) << " % ("
              << (s.kind == Disturbance::kPushed ? (s.which ? "right arm" : "left arm")
                  : s.kind == Disturbance::kKnocked
                      ? std::string(
                            sim::find_task(task)->objects[static_cast<std::size_t>(s.which)].body)
                      : std::string("both"))
              << ", " << std::lround(std::hypot(s.offset[0], s.offset[1]) * 1000) << " mm): stage "
              << r.stage << " of " << r.max_stage
              << (done ? ""
                       : std::string("  <- not finished (") + host::stop_reason_name(r.stop) +
                             (r.why.empty() ? "" : ": " + r.why) + ")")
              << "\n";
  }
  const double rate = static_cast<double>(ok) / static_cast<double>(states.size());
  std::cout << task << ": " << ok << " of " << states.size() << " disturbed states finished ("
            << std::lround(rate * 100) << " %; the aim is 90 %)\n";
  EXPECT_GE(ok, floor) << task << ": fewer disturbed states finished than before";
}

// Each task in two halves of 12 states (seeds 1-4, 5-8), so that no one test runs for minutes;
// the floor is what the half reaches now, less one.
struct Half {
  const char* task;
  std::uint64_t first, last;
  int floor;
};
void PrintTo(const Half& h, std::ostream* os) {
  *os << h.task << ", seeds " << h.first << "-" << h.last;
}
class Recovery : public ::testing::TestWithParam<Half> {};

TEST_P(Recovery, TheDemonstratorFinishesTheTaskFromDisturbedMidTaskStates) {
  const Half& h = GetParam();
  recovers_from_disturbed_states(h.task, h.first, h.last, h.floor);
}

INSTANTIATE_TEST_SUITE_P(
    Tasks, Recovery,
    ::testing::Values(Half{"peg_insertion", 1, 4, 11}, Half{"peg_insertion", 5, 8, 10},
                      Half{"slot_insertion", 1, 4, 10}, Half{"slot_insertion", 5, 8, 11},
                      Half{"hook_package", 1, 4, 11}, Half{"hook_package", 5, 8, 10},
                      Half{"pour_test_tube", 1, 4, 10}, Half{"pour_test_tube", 5, 8, 11},
                      Half{"thread_needle", 1, 4, 11}, Half{"thread_needle", 5, 8, 11}),
    [](const ::testing::TestParamInfo<Half>& i) {
      return std::string(i.param.task) + "_seeds_" + std::to_string(i.param.first) + "_to_" +
             std::to_string(i.param.last);
    });

}  // namespace
}  // namespace avaloha::testing
