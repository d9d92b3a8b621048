// One scripted demonstration in the host loop: plan from the world's start, waypoints through the
// IK stage, lockstep with the in-process simulation, recorded as an HDF5 episode.
#include <algorithm>
#include <filesystem>

#include <mujoco/mujoco.h>

#include "collect.hpp"
#include "host/controllers.hpp"
#include "host/episode_recorder.hpp"
#include "host/kin_solver.hpp"
#include "host/loop.hpp"
#include "sim/robot.hpp"
#include "sim/scripted.hpp"

namespace avaloha::cli {

namespace {

// The stage of the in-process world after every tick (the loop's thread, no allocation).
class StageSink final : public host::TickSink {
 public:
  StageSink(const sim::World& world, std::size_t capacity, host::EpisodeRecorder* next)
      : world_(world), next_(next) {
    stages_.reserve(capacity);
  }
  void on_tick(const host::TickRecord& r) noexcept override {
    if (stages_.size() < stages_.capacity()) stages_.push_back(world_.stage());
    if (!next_) return;
    // all_qpos: the whole simulation state, so the episode can be re-rendered (2-arm scene).
    next_->stage_extra(0, std::span<const double>(world_.data()->qpos,
                                                  static_cast<std::size_t>(world_.qpos_count())));
    next_->on_tick(r);
  }
  const std::vector<int>& stages() const { return stages_; }

 private:
  const sim::World& world_;
  host::EpisodeRecorder* next_;
  std::vector<int> stages_;
};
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

EpisodeResult run_scripted_episode(const EpisodeRequest& req) {
  sim::SimRobotOptions so;
  so.task = req.task;
  so.seed = req.seed;
  so.render = req.width > 0;
  so.width = std::max(16, req.width);
  so.height = std::max(16, req.height);
  sim::SimRobot robot(so);
  const sim::DemoPlan plan = sim::plan_demo(robot.world());
  host::WaypointController script(waypoints_of(plan), robot.control_period(), req.tail_s);
  host::KinSolver ik = host::KinSolver::for_arm_names({"left", "right", "middle"});
  ik.set_position_integral(req.position_integral);
  ik.set_manipulator_dls(req.manipulator_dls);
  for (int arm : {0, 1})
    ik.narrow_limits(arm, 3, -req.forearm_roll_limit, req.forearm_roll_limit);

  std::unique_ptr<host::EpisodeRecorder> recorder;
  if (!req.episode_path.empty()) {
    host::EpisodeInfo info;
    info.path = req.episode_path;
    info.task = req.task;
    info.seed = req.seed;
    info.fps = 1.0 / robot.control_period();
    info.backend = "sim";
    for (hal::Arm* a : robot.arms())
      for (int j = 0; j < a->joint_count(); ++j)
        info.joint_names.emplace_back(a->joint_name(j));
    for (hal::Camera* c : robot.cameras())
      info.cameras.push_back({std::string(c->name()), c->width(), c->height()});
    info.compression = req.compression;
    info.extras = {{"all_qpos", robot.world().qpos_count()}};
    recorder = std::make_unique<host::EpisodeRecorder>(info);
  }
  const std::size_t max_ticks =
      static_cast<std::size_t>((plan.duration + req.tail_s) / robot.control_period()) + 2;
  StageSink stages(robot.world(), max_ticks, recorder.get());
  host::LoopConfig lc;
  lc.period_ns = static_cast<std::int64_t>(std::llround(robot.control_period() * 1e9));
  lc.max_step = req.max_step;
  AligningController aligned(script, robot.world(), plan.alignments, robot.control_period());
  host::Loop loop(lc, robot.arms(), robot.cameras(), robot.clock(), aligned, &stages);
  loop.set_cartesian_solver(&ik);
  const hal::MonotonicClock wall;
  const std::int64_t started = wall.now_ns();
  const host::StopReason reason = loop.run(req.stop);

  EpisodeResult r;
  r.seed = req.seed;
  r.ticks = loop.ticks();
  r.stop = host::stop_reason_name(reason);
  r.why = loop.why();
  r.max_stage = robot.world().max_stage();
  r.stages = stages.stages();
  r.final_stage = r.stages.empty() ? 0 : r.stages.back();
  r.best_stage = 0;
  for (int s : r.stages)
    r.best_stage = std::max(r.best_stage, s);
  r.success = r.final_stage == r.max_stage;
  r.ik_failures = loop.safety().ik_failures;
  r.timing = loop.timing();
  r.wall_s = static_cast<double>(wall.now_ns() - started) / 1e9;
  r.safety = loop.safety();
  r.physics_s = robot.physics_ns() / 1e9;
  r.render_s = robot.render_ns() / 1e9;
  r.completed = reason == host::StopReason::kControllerFinished;
  for (hal::Arm* a : robot.arms())
    for (int j = 0; j < a->joint_count(); ++j)
      r.joint_names.emplace_back(a->joint_name(j));
  for (std::size_t i = 0; i < robot.world().object_count(); ++i)
    r.objects_end.emplace_back(std::string(robot.world().object_name(i)),
                               robot.world().object_pose(i).pos);
  if (recorder) {
    recorder->set_attribute("stop", r.stop);
    recorder->set_attribute("stage", static_cast<std::int64_t>(r.final_stage));
    recorder->set_attribute("max_stage", static_cast<std::int64_t>(r.max_stage));
    recorder->set_attribute("success", static_cast<std::int64_t>(r.success ? 1 : 0));
    if (r.completed) {
      r.saved = recorder->finish();
      r.write_s = recorder->write_ns() / 1e9;
      if (!r.saved) r.why = recorder->error();
    }
    // Not completed (Ctrl-C, a fault): the recorder's destructor leaves only a .partial file.
  }
  return r;
}

}  // namespace avaloha::cli
