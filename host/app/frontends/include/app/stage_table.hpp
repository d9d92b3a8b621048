// The results of evaluation rollouts and the paper's stage table (per checkpoint, % of episodes
// reaching each stage), the seeds check and the worker processes: no policy, no video, so any
// front end (eval, the sweep runner) and the tests can use them.
#pragma once

#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "sim/task.hpp"

namespace avaloha::app {

struct EvalRollout {
  std::uint64_t seed = 0;
  std::size_t checkpoint = 0;  // index among the evaluated checkpoints
  int best_stage = 0, final_stage = 0;
  std::int64_t ticks = 0;
  std::string stop, why;
  std::int64_t inferences = 0, late_chunks = 0;
  double inference_ms_mean = 0, inference_ms_max = 0;
  std::string episode;  // the recorded episode, when one was asked for
  std::string video;    // its camera video, when one was written
};
nlohmann::json to_json(const EvalRollout& r);
EvalRollout eval_rollout_from_json(const nlohmann::json& j);  // throws ConfigError

// Refuses evaluation seeds a dataset was collected with (its index.json); throws ConfigError
// naming the first overlapping seed and where to start instead.
void check_eval_seeds(const std::string& dataset_dir, std::uint64_t seed_start, int episodes);

// Runs `argv_per_worker.size()` copies of this program (/proc/self/exe) at once; `poll` is called
// about twice a second while they run. Returns how many failed (non-zero exit or a signal).
int run_worker_processes(const std::vector<std::vector<std::string>>& argv_per_worker,
                         const std::function<void()>& poll);

struct StageTable {
  std::string task;
  std::vector<std::string> stages, labels;   // columns; one label per checkpoint
  std::vector<std::vector<double>> percent;  // [checkpoint][stage], % of episodes reaching it
  std::size_t best = 0;                      // by the last stage, then the ones before it
  std::string markdown() const;
  std::string csv() const;
};
// Each rollout counts toward every stage up to its best; `episodes` per checkpoint.
StageTable tabulate_stages(const sim::TaskInfo& task, const std::vector<std::string>& labels,
                           const std::vector<EvalRollout>& rollouts, int episodes);
}  // namespace avaloha::app
