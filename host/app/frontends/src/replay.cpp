// Replay as a session: backend sim at the episode's task and seed, controller replay.
#include "app/replay.hpp"

#include <algorithm>

#include "app/session.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

ReplayResult replay_actions(const std::string& task, std::uint64_t seed,
                            const std::vector<double>& actions, int joints,
                            const std::string& where) {
  RunConfig c;
  c.backend = BackendKind::kSim;
  c.task = task;
  if (c.task.empty()) throw ConfigError(where + " has no task: cannot replay it");
  c.seed = seed;
  c.controller.type = ControllerType::kReplay;
  const auto ticks = joints > 0 ? static_cast<std::int64_t>(actions.size()) / joints : 0;
  for (std::int64_t t = 0; t < ticks; ++t)
    c.controller.rows.emplace_back(actions.begin() + t * joints,
                                   actions.begin() + (t + 1) * joints);
  if (c.controller.rows.empty()) throw ConfigError(where + " has no recorded actions to replay");
  c.out.clear();
  Session session(c, where);
  const int scene = static_cast<int>(session.backend().sim->world().joint_count());
  if (scene != joints)
    throw ConfigError(where + " has " + std::to_string(joints) + " joints; the " + c.task +
                      " scene has " + std::to_string(scene));
  const RunReport r = session.run();
  ReplayResult out;
  out.stop = r.stop;
  out.final_stage = r.stages.empty() ? 0 : r.stages.back();
  for (int s : r.stages)
    out.best_stage = std::max(out.best_stage, s);
  return out;
}

ReplayResult replay_episode(const host::EpisodeReader& ep, const std::string& path) {
  const std::string task = ep.text_attribute("task");
  if (task.empty()) throw ConfigError(path + " has no task attribute: cannot replay it");
  ReplayResult out =
      replay_actions(task, static_cast<std::uint64_t>(ep.number_attribute("seed", 0)), ep.action(),
                     ep.joints(), path);
  out.recorded_stage = static_cast<int>(ep.number_attribute("stage", -1));
  out.matches = out.final_stage == out.recorded_stage;
  return out;
}

}  // namespace avaloha::app
