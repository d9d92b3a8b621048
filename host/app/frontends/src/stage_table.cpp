#include "app/stage_table.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <thread>

#include "app/run_config.hpp"
#include "hal/json_file.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

json to_json(const EvalRollout& r) {
  json j = {{"seed", r.seed},
            {"checkpoint", r.checkpoint},
            {"best_stage", r.best_stage},
            {"final_stage", r.final_stage},
            {"ticks", r.ticks},
            {"stop", r.stop},
            {"inferences", r.inferences},
            {"late_chunks", r.late_chunks},
            {"inference_ms_mean", r.inference_ms_mean},
            {"inference_ms_max", r.inference_ms_max},
            {"why", r.why}};
  if (!r.video.empty()) j["video"] = r.video;
  return j;
}

EvalRollout eval_rollout_from_json(const json& j) {
  try {
    EvalRollout r;
    r.seed = j.at("seed").get<std::uint64_t>();
    r.checkpoint = j.at("checkpoint").get<std::size_t>();
    r.best_stage = j.at("best_stage").get<int>();
    r.final_stage = j.at("final_stage").get<int>();
    r.ticks = j.at("ticks").get<std::int64_t>();
    r.stop = j.at("stop").get<std::string>();
    r.inferences = j.at("inferences").get<std::int64_t>();
    r.late_chunks = j.at("late_chunks").get<std::int64_t>();
    r.inference_ms_mean = j.at("inference_ms_mean").get<double>();
    r.inference_ms_max = j.at("inference_ms_max").get<double>();
    r.why = j.value("why", "");
    r.video = j.value("video", "");
    return r;
  } catch (const json::exception& e) {
    throw ConfigError(std::string("an eval rollout record: ") + e.what());
  }
}

void check_eval_seeds(const std::string& dataset_dir, std::uint64_t seed_start, int episodes) {
  const auto where = (fs::path(dataset_dir) / "index.json").string();
  if (!fs::exists(where)) throw ConfigError("--dataset: no index.json in " + dataset_dir);
  std::set<std::uint64_t> used;
  try {
    const json idx = hal::read_json_file(where, "--dataset: index");
    if (!idx.is_object() || (idx.contains("attempts") && !idx["attempts"].is_array()))
      throw ConfigError(where + ": must be {\"attempts\": [...]} as avaloha collect writes it");
    std::size_t i = 0;
    for (const auto& a : idx.value("attempts", json::array()))
      used.insert(static_cast<std::uint64_t>(
          hal::int_field(a, "seed", 0, 0, std::numeric_limits<std::int64_t>::max(),
                         where + " attempts[" + std::to_string(i++) + "]")));
  } catch (const hal::JsonFileError& e) {
    throw ConfigError(e.what());
  }
  for (int i = 0; i < episodes; ++i) {
    const auto seed = seed_start + static_cast<std::uint64_t>(i);
    if (used.count(seed))
      throw ConfigError("--seed-start " + std::to_string(seed_start) + ": seed " +
                        std::to_string(seed) + " was a training seed in " + dataset_dir +
                        "; start past " + std::to_string(*used.rbegin()));
  }
}

int run_worker_processes(const std::vector<std::vector<std::string>>& argv_per_worker,
                         const std::function<void()>& poll) {
  std::vector<pid_t> children;
  for (auto args : argv_per_worker) {
    std::vector<char*> argv;
    for (auto& a : args)
      argv.push_back(a.data());
    argv.push_back(nullptr);
    const pid_t pid = fork();
    if (pid == 0) {
      execv("/proc/self/exe", argv.data());
      _exit(127);
    }
    if (pid > 0) children.push_back(pid);
  }
  int failed = static_cast<int>(argv_per_worker.size() - children.size());  // fork failures
  std::size_t alive = children.size();
  while (alive > 0) {
    int status = 0;
    const pid_t done = waitpid(-1, &status, WNOHANG);
    if (done > 0) {
      --alive;
      if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) ++failed;
      continue;
    }
    if (poll) poll();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  return failed;
}

StageTable tabulate_stages(const sim::TaskInfo& task, const std::vector<std::string>& labels,
                           const std::vector<EvalRollout>& rollouts, int episodes) {
  StageTable t;
  t.task = std::string(task.name);
  for (const auto& n : task.stage_names)
    t.stages.emplace_back(n);
  t.labels = labels;
  const int stages = task.max_stage;
  t.percent.assign(labels.size(), std::vector<double>(static_cast<std::size_t>(stages), 0.0));
  for (const auto& r : rollouts) {
    if (r.checkpoint >= labels.size())
      throw ConfigError("a rollout of checkpoint " + std::to_string(r.checkpoint) + " of " +
                        std::to_string(labels.size()));
    for (int s = 1; s <= stages && s <= r.best_stage; ++s)
      t.percent[r.checkpoint][static_cast<std::size_t>(s - 1)] += 100.0 / episodes;
  }
  for (std::size_t k = 1; k < t.percent.size(); ++k)
    if (std::lexicographical_compare(t.percent[t.best].rbegin(), t.percent[t.best].rend(),
                                     t.percent[k].rbegin(), t.percent[k].rend()))
      t.best = k;
  return t;
}

namespace {
std::string whole(double v) {
  char b[16];
  std::snprintf(b, sizeof b, "%.0f", v);
  return b;
}
}  // namespace

std::string StageTable::markdown() const {
  std::ostringstream md;
  md << "| checkpoint |";
  for (const auto& n : stages)
    md << " " << n << " |";
  md << "\n|---|";
  for (std::size_t s = 0; s < stages.size(); ++s)
    md << "---|";
  md << "\n";
  for (std::size_t k = 0; k < percent.size(); ++k) {
    md << "| " << labels[k] << (k == best && percent.size() > 1 ? " (best)" : "") << " |";
    for (const double v : percent[k])
      md << " " << whole(v) << " |";
    md << "\n";
  }
  return md.str();
}

std::string StageTable::csv() const {
  std::ostringstream csv;
  csv << "checkpoint";
  for (const auto& n : stages)
    csv << "," << n;
  csv << "\n";
  for (std::size_t k = 0; k < percent.size(); ++k) {
    csv << labels[k];
    for (const double v : percent[k])
      csv << "," << whole(v);
    csv << "\n";
  }
  return csv.str();
}

}  // namespace avaloha::app
