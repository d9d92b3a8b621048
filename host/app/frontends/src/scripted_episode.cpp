// One scripted demonstration as a session on the in-process simulation (`avaloha collect`,
// `demo`, `replay`'s reference).
#include "app/scripted_episode.hpp"

#include <algorithm>

#include "app/run_config.hpp"
#include "app/session.hpp"
#include "sim/robot.hpp"
#include "sim/scripted.hpp"

namespace avaloha::app {

RunConfig scripted_run_config(const EpisodeRequest& req) {
  RunConfig c;
  c.backend = BackendKind::kSim;
  c.task = req.task;
  c.seed = req.seed;
  c.controller.type = ControllerType::kScripted;
  c.controller.tail_s = req.tail_s;
  if (req.dagger) {
    c.controller.dagger = req.dagger;
    c.controller.type = req.driver.empty() ? ControllerType::kHold : ControllerType::kAct;
    c.controller.checkpoint = req.driver;
    c.ticks = req.max_ticks;
  }
  c.cameras.render = req.width > 0;
  c.cameras.width = std::max(16, req.width);
  c.cameras.height = std::max(16, req.height);
  c.ik.position_integral = req.position_integral;
  c.ik.manipulator_dls = req.manipulator_dls;
  c.ik.forearm_roll_limit = req.forearm_roll_limit;
  c.max_step_rad = req.max_step;
  c.record.episode = req.episode_path;
  c.record.compression = req.compression;
  c.record.format = req.format;
  c.record.codec = req.codec;
  c.record.task_text = req.task_text;
  c.record.keep_failed = req.keep_failed;
  c.record.all_qpos = true;
  c.out.clear();  // the episode only
  return c;
}

EpisodeResult run_scripted_episode(const EpisodeRequest& req) {
  if (!sim::has_demonstrator(req.task))
    throw sim::SimError("task " + req.task + " has no scripted demonstrator");
  const std::string what = req.dagger ? "dagger " : "scripted ";
  Session session(scripted_run_config(req), what + req.task + " seed " + std::to_string(req.seed));
  const RunReport rep = session.run(req.stop);
  Backend& b = session.backend();
  const sim::World& world = b.sim->world();

  EpisodeResult r;
  r.seed = req.seed;
  r.ticks = rep.ticks;
  r.stop = host::stop_reason_name(rep.stop);
  r.why = rep.why;
  r.max_stage = world.max_stage();
  r.stages = rep.stages;
  r.final_stage = r.stages.empty() ? 0 : r.stages.back();
  r.best_stage = 0;
  for (int s : r.stages)
    r.best_stage = std::max(r.best_stage, s);
  r.success = r.final_stage == r.max_stage;
  // A DAgger episode may also run out of ticks (the policy never finishes by itself).
  r.completed = rep.stop == host::StopReason::kControllerFinished ||
                (req.dagger && rep.stop == host::StopReason::kTicksDone);
  r.saved = !rep.episode_path.empty();
  if (r.completed && !rep.episode_error.empty()) r.why = rep.episode_error;
  r.timing = session.loop().timing();
  r.safety = session.loop().safety();
  r.ik_failures = r.safety.ik_failures;
  r.wall_s = rep.wall_s;
  r.physics_s = static_cast<double>(b.sim->physics_ns()) / 1e9;
  r.render_s = static_cast<double>(b.sim->render_ns()) / 1e9;
  r.write_s = rep.episode_write_s;
  r.joint_names = b.joint_names();
  if (rep.json.contains("dagger")) r.dagger = rep.json["dagger"];
  for (std::size_t i = 0; i < world.object_count(); ++i)
    r.objects_end.emplace_back(std::string(world.object_name(i)), world.object_pose(i).pos);
  return r;
}

}  // namespace avaloha::app
