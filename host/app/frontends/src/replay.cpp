// Replay as a session: backend sim at the episode's task and seed, controller replay.
#include "app/replay.hpp"

#include <algorithm>

#include "app/session.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

ReplayResult replay_episode(const host::EpisodeReader& ep, const std::string& path) {
  RunConfig c;
  c.backend = BackendKind::kSim;
  c.task = ep.text_attribute("task");
  if (c.task.empty()) throw ConfigError(path + " has no task attribute: cannot replay it");
  c.seed = static_cast<std::uint64_t>(ep.number_attribute("seed", 0));
  c.controller.type = ControllerType::kReplay;
  for (std::int64_t t = 0; t < ep.ticks(); ++t)
    c.controller.rows.emplace_back(ep.action().begin() + t * ep.joints(),
                                   ep.action().begin() + (t + 1) * ep.joints());
  if (c.controller.rows.empty()) throw ConfigError(path + " has no recorded actions to replay");
  c.out.clear();
  Session session(c, path);
  const int joints = static_cast<int>(session.backend().sim->world().joint_count());
  if (joints != ep.joints())
    throw ConfigError(path + " has " + std::to_string(ep.joints()) + " joints; the " + c.task +
                      " scene has " + std::to_string(joints));
  const RunReport r = session.run();
  ReplayResult out;
  out.stop = r.stop;
  out.final_stage = r.stages.empty() ? 0 : r.stages.back();
  for (int s : r.stages)
    out.best_stage = std::max(out.best_stage, s);
  out.recorded_stage = static_cast<int>(ep.number_attribute("stage", -1));
  out.matches = out.final_stage == out.recorded_stage;
  return out;
}

}  // namespace avaloha::app
