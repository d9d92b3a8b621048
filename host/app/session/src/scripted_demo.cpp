// The task's demonstrator as a controller: the plan's waypoints with closed-loop alignments.
#include "app/scripted_demo.hpp"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>

namespace avaloha::app {

namespace {

// A direction given in an object's frame, in the world's.
std::array<double, 3> rotated(const sim::Pose& pose, const std::array<double, 3>& local) noexcept {
  std::array<double, 3> out;
  mju_rotVecQuat(out.data(), local.data(), pose.quat.data());
  return out;
}
// A point given in an object's frame, in the world's.
std::array<double, 3> point_of(const sim::Pose& pose, const std::array<double, 3>& local) noexcept {
  const auto r = rotated(pose, local);
  return {pose.pos[0] + r[0], pose.pos[1] + r[1], pose.pos[2] + r[2]};
}

// The scripted waypoints, plus the plan's closed-loop alignments: the hand is shifted until the
// object it holds lines up with the other (object poses from the in-process world).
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
    const double t = static_cast<double>(in.tick) * period_s_;
    for (std::size_t i = 0; i < alignments_.size(); ++i) {
      const sim::Alignment& a = alignments_[i];
      if (t < a.from_t || t > a.to_t) continue;
      const auto moved =
          point_of(world_.object_pose(static_cast<std::size_t>(a.moved)), a.moved_point);
      const sim::Pose ref_pose = world_.object_pose(static_cast<std::size_t>(a.reference));
      const auto ref = point_of(ref_pose, a.reference_point);
      std::array<double, 3> err{};
      for (int k = 0; k < 3; ++k)
        err[k] = ref[k] + a.offset[k] - moved[k];
      if (a.free_axis != std::array<double, 3>{}) {
        const auto axis = rotated(ref_pose, a.free_axis);
        const double along = err[0] * axis[0] + err[1] * axis[1] + err[2] * axis[2];
        for (int k = 0; k < 3; ++k)
          err[k] -= along * axis[k];
      }
      for (int k = 0; k < 3; ++k) {
        if (!a.mask[k]) continue;
        shifts_[i][k] += a.gain * std::clamp(err[k], -0.01, 0.01);
        shifts_[i][k] = std::clamp(shifts_[i][k], -0.04, 0.04);
      }
      auto& c = out.cartesian[static_cast<std::size_t>(a.arm)];
      for (int k = 0; k < 3; ++k)
        c.position[k] += shifts_[i][k];
    }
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

}  // namespace avaloha::app
