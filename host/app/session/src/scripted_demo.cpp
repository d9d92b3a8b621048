// The task's demonstrator as a controller: the plan's waypoints with closed-loop alignments.
#include "app/scripted_demo.hpp"

#include <algorithm>
#include <cmath>

namespace avaloha::app {

namespace {

// The plan's closed-loop alignments at plan time t: each hand is shifted until the object it
// holds lines up with the other (object poses from the in-process world).
void align(const sim::World& world, const std::vector<sim::Alignment>& alignments,
           std::vector<std::array<double, 3>>& shifts, double t, host::Command& out) noexcept {
  for (std::size_t i = 0; i < alignments.size(); ++i) {
    const sim::Alignment& a = alignments[i];
    if (t < a.from_t) continue;
    if (t > a.to_t) {
      if (a.keep)
        for (int k = 0; k < 3; ++k)
          out.cartesian[static_cast<std::size_t>(a.arm)].position[k] += shifts[i][k];
      continue;
    }
    std::array<double, 3> moved;
    if (a.moved == sim::Alignment::kFingers) {
      const auto low = world.lowest_finger_point(a.arm == 0 ? "left" : "right");
      if (!low) continue;
      moved = *low;
    } else if (a.moved == sim::Alignment::kHand) {
      const auto site =
          world.site_pose(a.arm == 0 ? "left_gripper_control" : "right_gripper_control");
      if (!site) continue;
      moved = sim::world_point(*site, a.moved_point);
    } else {
      moved = sim::world_point(world.object_pose(static_cast<std::size_t>(a.moved)), a.moved_point);
    }
    const sim::Pose ref_pose = a.reference == sim::Alignment::kWorld
                                   ? sim::Pose{{0, 0, 0}, {1, 0, 0, 0}}
                                   : world.object_pose(static_cast<std::size_t>(a.reference));
    const auto ref = sim::world_point(ref_pose, a.reference_point);
    std::array<double, 3> err{};
    for (int k = 0; k < 3; ++k)
      err[k] = ref[k] + a.offset[k] - moved[k];
    if (a.free_axis != std::array<double, 3>{}) {
      const auto axis = sim::world_point({{}, ref_pose.quat}, a.free_axis);
      const double along = err[0] * axis[0] + err[1] * axis[1] + err[2] * axis[2];
      for (int k = 0; k < 3; ++k)
        err[k] -= along * axis[k];
    }
    for (int k = 0; k < 3; ++k) {
      if (!a.mask[k]) continue;
      shifts[i][k] += a.gain * std::clamp(err[k], -0.01, 0.01);
      shifts[i][k] = std::clamp(shifts[i][k], -0.04, 0.04);
    }
    auto& c = out.cartesian[static_cast<std::size_t>(a.arm)];
    for (int k = 0; k < 3; ++k)
      c.position[k] += shifts[i][k];
  }
}

// The scripted waypoints, plus the plan's closed-loop alignments.
class AligningController final : public host::Controller {
 public:
  AligningController(host::WaypointController& script, const sim::World& world,
                     std::vector<sim::Alignment> alignments, double period_s)
      : script_(script), world_(world), alignments_(std::move(alignments)), period_s_(period_s) {
    shifts_.resize(alignments_.size());
  }
  const char* name() const noexcept override { return "scripted"; }
  void start(const host::TickInput& first) override { script_.start(first); }
  bool finished() const noexcept override { return script_.finished(); }
  bool decide(const host::TickInput& in, host::Command& out) noexcept override {
    const bool r = script_.decide(in, out);
    align(world_, alignments_, shifts_, static_cast<double>(in.tick) * period_s_, out);
    return r;
  }

 private:
  host::WaypointController& script_;
  const sim::World& world_;
  std::vector<sim::Alignment> alignments_;
  std::vector<std::array<double, 3>> shifts_;
  double period_s_;
};

}  // namespace

std::vector<std::vector<host::Waypoint>> waypoints_of(const sim::DemoPlan& plan) {
  std::vector<std::vector<host::Waypoint>> out(plan.arms.size());
  for (std::size_t a = 0; a < plan.arms.size(); ++a) {
    for (const sim::PlanPoint& p : plan.arms[a]) {
      host::Waypoint w;
      w.t = p.t;
      if (p.look_at) {
        w.target.kind = host::CartesianTarget::Kind::kLookAt;
        w.target.point = p.pos;
        w.target.distance = p.distance;
      } else {
        w.target.kind = host::CartesianTarget::Kind::kPose;
        w.target.position = p.pos;
        w.target.orientation = p.quat;
        w.target.gripper = p.gripper;
      }
      out[a].push_back(w);
    }
  }
  return out;
}

ScriptedDemo::ScriptedDemo(const sim::World& world, double period_s, double tail_s)
    : world_(world),
      plan_(sim::plan_demo(world)),
      period_s_(period_s),
      tail_s_(tail_s),
      script_(waypoints_of(plan_), period_s, tail_s) {}

ScriptedDemo::~ScriptedDemo() = default;

std::unique_ptr<host::Controller> ScriptedDemo::make_controller() {
  return std::make_unique<AligningController>(script_, world_, plan_.alignments, period_s_);
}

std::size_t ScriptedDemo::max_ticks() const noexcept {
  return static_cast<std::size_t>((plan_.duration + tail_s_) / period_s_) + 2;
}

RecoveringDemo::RecoveringDemo(const sim::World& world, double period_s, double tail_s)
    : world_(world), period_s_(period_s), tail_s_(tail_s) {
  if (!sim::has_demonstrator(world.task().name))
    throw sim::SimError("no scripted demonstrator for task '" + std::string(world.task().name) +
                        "'");
}

RecoveringDemo::~RecoveringDemo() = default;

void RecoveringDemo::begin(const host::TickInput& now) {
  // The lockstep simulation's re-planning moments (a takeover, the end of a release) are the only
  // ticks of this controller that allocate; it exists on the sim backend only.
  sim::DemoPlan task = sim::plan_demo(world_);
  if (task.settle) {  // the hands as they are, a moment
    // Pause after pause, each from where the hands are measured, a hand sagged a little each
    // time and went down onto the objects: a pause that follows one keeps its targets.
    if (plan_.settle) task.arms = plan_.arms;
    play(now, std::move(task), 0.0, Phase::kTask);
    return;
  }
  const auto hands = sim::hand_states(world_);
  bool some = false, all = true;
  for (std::size_t s = 0; s < 2; ++s) {
    if (task.holds[s] < 0) continue;
    if (hands[s].holds == task.holds[s])
      some = true;
    else
      all = false;
  }
  if (some && all) {
    // The hands hold what the plan has them hold by then: on from there.
    play(now, std::move(task), task.held_from, Phase::kTask);
    ++continued_;
  } else {
    play(now, sim::plan_release(world_), 0.0, Phase::kRelease);
  }
}

void RecoveringDemo::play(const host::TickInput& now, sim::DemoPlan plan, double from_s,
                          Phase phase) {
  plan_ = std::move(plan);
  script_ = std::make_unique<host::WaypointController>(waypoints_of(plan_), period_s_,
                                                       tail_of(plan_, phase));
  script_->start(now);
  shifts_.assign(plan_.alignments.size(), {});
  from_tick_ = now.tick;
  from_s_ = from_s;
  phase_ = phase;
}

void RecoveringDemo::start(const host::TickInput& first) {
  takeovers_ = 1;
  continued_ = retries_ = waits_ = 0;
  begin(first);
}

void RecoveringDemo::resume(const host::TickInput& now) noexcept {
  ++takeovers_;
  retries_ = waits_ = 0;
  try {
    begin(now);
  } catch (const std::exception&) {
    phase_ = Phase::kDone;  // no plan: the arms hold (the task is known; this does not happen)
  }
}

bool RecoveringDemo::decide(const host::TickInput& in, host::Command& out) noexcept {
  if (phase_ == Phase::kDone || !script_) return false;
  const double t = from_s_ + static_cast<double>(in.tick - from_tick_) * period_s_;
  for (std::size_t a = 0; a < plan_.arms.size() && a < in.arms.size(); ++a) {
    if (plan_.arms[a].empty()) continue;
    out.valid[a] = false;
    out.cartesian[a] = script_->at(static_cast<int>(a), t);
  }
  if (phase_ == Phase::kTask) align(world_, plan_.alignments, shifts_, t, out);
  if (phase_ == Phase::kTask && plan_.replan_if && waits_ < kWaits && plan_.replan_if(world_)) {
    ++waits_;  // the world changed under the plan: plan again from it, and that is no retry
    try {
      begin(in);
    } catch (const std::exception&) {
      phase_ = Phase::kDone;
    }
    return true;
  }
  if (phase_ == Phase::kRelease && t >= plan_.duration) {
    try {
      play(in, sim::plan_demo(world_), 0.0, Phase::kTask);  // from where the objects lie now
    } catch (const std::exception&) {
      phase_ = Phase::kDone;
    }
  } else if (phase_ == Phase::kTask && t >= plan_.duration + tail_of(plan_, phase_)) {
    if ((plan_.settle || plan_.step) && waits_ < kWaits) {  // plan again, and that is no retry
      ++waits_;
      try {
        begin(in);
      } catch (const std::exception&) {
        phase_ = Phase::kDone;
      }
      return true;
    }
    // A plan that ended short of the task (the object slipped, a grasp that missed) is tried
    // again from where things are, as an expert would, a bounded number of times.
    if (world_.stage() < world_.max_stage() && retries_ < kRetries) {
      ++retries_;
      try {
        begin(in);
      } catch (const std::exception&) {
        phase_ = Phase::kDone;
      }
    } else {
      phase_ = Phase::kDone;
    }
  }
  return true;
}

}  // namespace avaloha::app
