// Evaluating ACT checkpoints in the simulation: one rollout as a session (the policy controller in
// host::Loop) with its video, and the stage table as a plot.
#pragma once

#include <string>

#include "app/stage_table.hpp"
#include "host/act/policy.hpp"

namespace avaloha::app {

struct EvalRolloutRequest {
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  int ticks = 0;             // 0: the task's episode length
  std::string checkpoint;    // the policy's folder (named in the session's config)
  std::string episode_path;  // non-empty: record the rollout there (and a video beside it)
};
// One rollout of `policy` from the task's start for `seed`; throws ConfigError for a bad task.
EvalRollout run_eval_rollout(const act::ActPolicy& policy, const EvalRolloutRequest& request);

// The table as a grouped bar chart (PNG); false when it cannot be written.
bool plot_stage_table(const StageTable& table, const std::string& path);

}  // namespace avaloha::app
