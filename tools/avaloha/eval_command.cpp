// `avaloha eval`: ACT checkpoints rolled out in the simulation, each in the host loop with the
// policy controller, on seeded starts that do not overlap the training seeds, in parallel worker
// processes; the paper's stage table (per stage, % of episodes) as markdown, CSV and a plot, and
// videos of the first rollouts.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "app/eval.hpp"
#include "app/run_config.hpp"
#include "common.hpp"
#include "host/act/policy.hpp"
#include "sim/task.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct Options {
  std::vector<std::string> checkpoints;
  std::string task = "peg_insertion", out = "out/eval", dataset;
  int episodes = 20, jobs = 2, ticks = 0, videos = 2, threads = 1;
  std::uint64_t seed_start = 1000;
  double ensemble = -1;  // >= 0: temporal ensembling with this coefficient
  int n_action_steps = 0;
  bool json_out = false;
  std::string worker;  // "FIRST:LAST:FILE" (internal: one worker's share)
};

act::ActPolicy load_policy(const std::string& dir, const Options& o) {
  auto p = act::ActPolicy::load(dir);
  try {
    if (o.ensemble >= 0)
      p.set_execution(1, o.ensemble);
    else if (o.n_action_steps > 0)
      p.set_execution(o.n_action_steps, std::nullopt);
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--n-action-steps: ") + e.what());
  }
  return p;
}

int run_worker(const Options& o) {
  unsigned first = 0, last = 0;
  char file[4096] = {0};
  if (std::sscanf(o.worker.c_str(), "%u:%u:%4095s", &first, &last, file) != 3)
    throw UsageError("--worker FIRST:LAST:FILE");
  act::ActPolicy::set_threads(o.threads);
  std::ofstream out(file, std::ios::app);
  for (std::size_t ci = 0; ci < o.checkpoints.size(); ++ci) {
    const auto policy = load_policy(o.checkpoints[ci], o);
    for (unsigned i = first; i < last; ++i) {
      app::EvalRolloutRequest q;
      q.task = o.task;
      q.seed = o.seed_start + i;
      q.ticks = o.ticks;
      q.checkpoint = o.checkpoints[ci];
      if (ci == 0 && static_cast<int>(i) < o.videos)
        q.episode_path =
            (fs::path(o.out) / ("rollout_seed" + std::to_string(q.seed) + ".hdf5")).string();
      auto r = app::run_eval_rollout(policy, q);
      r.checkpoint = ci;
      out << app::to_json(r).dump() << "\n" << std::flush;
    }
  }
  return 0;
}

// The worker command lines: each takes a share of the seeds and appends its rollouts to a file.
std::vector<std::vector<std::string>> worker_argvs(const Options& o, int jobs,
                                                   std::vector<std::string>& files) {
  std::vector<std::vector<std::string>> argvs;
  for (int j = 0; j < jobs; ++j) {
    const int first = o.episodes * j / jobs, last = o.episodes * (j + 1) / jobs;
    const auto file = (fs::path(o.out) / ("worker_" + std::to_string(j) + ".jsonl")).string();
    fs::remove(file);
    files.push_back(file);
    std::vector<std::string> args = {
        "avaloha",      "eval",
        "--task",       o.task,
        "--out",        o.out,
        "--seed-start", std::to_string(o.seed_start),
        "--ticks",      std::to_string(o.ticks),
        "--videos",     std::to_string(o.videos),
        "--threads",    std::to_string(o.threads),
        "--worker",     std::to_string(first) + ":" + std::to_string(last) + ":" + file};
    if (o.ensemble >= 0)
      args.insert(args.end(), {"--temporal-ensemble", std::to_string(o.ensemble)});
    if (o.n_action_steps > 0)
      args.insert(args.end(), {"--n-action-steps", std::to_string(o.n_action_steps)});
    for (const auto& c : o.checkpoints)
      args.insert(args.end(), {"--checkpoint", c});
    argvs.push_back(std::move(args));
  }
  return argvs;
}

std::vector<app::EvalRollout> read_rollouts(const std::vector<std::string>& files) {
  std::vector<app::EvalRollout> rows;
  for (const auto& f : files) {
    std::ifstream in(f);
    for (std::string line; std::getline(in, line);)
      if (!line.empty()) rows.push_back(app::eval_rollout_from_json(json::parse(line)));
  }
  return rows;
}

// Checks every checkpoint loads (here, with the tensor named, not in a worker) and fits the scene.
void check_checkpoints(Options& o) {
  for (auto& c : o.checkpoints) {
    if (fs::is_directory(fs::path(c) / "pretrained_model"))
      c = (fs::path(c) / "pretrained_model").string();
    try {
      const auto p = load_policy(c, o);
      if (p.config().state_dim != 21 && p.config().state_dim != 14)
        throw UsageError(c + ": a " + std::to_string(p.config().state_dim) +
                         "-joint policy; the simulation has 21 joints (3 arms) or 14 (2 arms)");
    } catch (const std::runtime_error& e) {
      throw UsageError(e.what());
    }
  }
}

int run_eval(Options o) {
  if (!o.worker.empty()) return run_worker(o);
  if (o.checkpoints.empty()) throw UsageError("--checkpoint: give one or more checkpoint folders");
  const auto* task = sim::find_task(o.task);
  if (!task) throw UsageError("--task " + o.task + ": use " + std::string(sim::task_names()));
  if (o.episodes <= 0 || o.jobs <= 0) throw UsageError("--episodes and --jobs must be > 0");
  check_checkpoints(o);
  if (!o.dataset.empty()) app::check_eval_seeds(o.dataset, o.seed_start, o.episodes);
  fs::create_directories(o.out);
  std::vector<std::string> files;
  const auto argvs = worker_argvs(o, std::min(o.jobs, o.episodes), files);
  const int total = o.episodes * static_cast<int>(o.checkpoints.size());
  const auto t0 = std::chrono::steady_clock::now();
  int shown = -1;
  const int failed = app::run_worker_processes(argvs, [&] {
    int n = 0;
    for (const auto& f : files) {
      std::ifstream in(f);
      for (std::string line; std::getline(in, line);)
        n += !line.empty();
    }
    if (n == shown || o.json_out) return;
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cerr << "  " << n << "/" << total << " rollouts, " << static_cast<int>(s) << " s"
              << (n > 0 ? ", about " + std::to_string(static_cast<int>(s / n * (total - n))) +
                              " s left"
                        : "")
              << "\n";
    shown = n;
  });
  if (failed) throw std::runtime_error(std::to_string(failed) + " eval worker(s) failed");
  const auto rows = read_rollouts(files);
  std::vector<std::string> labels;
  for (const auto& c : o.checkpoints)
    labels.push_back(fs::path(c).parent_path().filename().string());
  const auto table = app::tabulate_stages(*task, labels, rows, o.episodes);
  std::ofstream(fs::path(o.out) / "stages.md") << table.markdown();
  std::ofstream(fs::path(o.out) / "stages.csv") << table.csv();
  const auto png = (fs::path(o.out) / "stages.png").string();
  if (!app::plot_stage_table(table, png)) std::cerr << "warning: cannot write " << png << "\n";
  json videos = json::array(), rollouts = json::array();
  double inf_ms = 0;
  for (const auto& r : rows) {
    if (!r.video.empty()) videos.push_back(r.video);
    inf_ms += r.inference_ms_mean;
    rollouts.push_back(app::to_json(r));
  }
  json report = {{"task", o.task},
                 {"episodes", o.episodes},
                 {"seeds", {o.seed_start, o.seed_start + o.episodes - 1}},
                 {"stages", table.stages},
                 {"percent", table.percent},
                 {"checkpoints", o.checkpoints},
                 {"best", o.checkpoints[table.best]},
                 {"inference_ms_mean", rows.empty() ? 0.0 : inf_ms / rows.size()},
                 {"videos", videos},
                 {"table", (fs::path(o.out) / "stages.md").string()},
                 {"plot", png},
                 {"rollouts", rollouts}};
  std::ofstream(fs::path(o.out) / "eval.json") << report.dump(2) << "\n";
  if (o.json_out) {
    print_json(report);
  } else {
    std::cout << "avaloha eval: " << o.task << ", " << o.episodes << " episodes (seeds "
              << o.seed_start << ".." << o.seed_start + o.episodes - 1 << ") per checkpoint\n"
              << table.markdown() << "  table, CSV, plot and eval.json in " << o.out << "\n";
    for (const auto& v : videos)
      std::cout << "  video: " << v.get<std::string>() << "\n";
  }
  return 0;
}

}  // namespace

void register_eval(CLI::App& app) {
  auto o = std::make_shared<Options>();
  auto* c = app.add_subcommand("eval", summary("eval"));
  c->add_option("--checkpoint", o->checkpoints,
                "checkpoint folder(s) (pretrained_model/ or its parent); several: the best is "
                "named")
      ->required();
  c->add_option("--task", o->task)->capture_default_str();
  c->add_option("--episodes", o->episodes, "per checkpoint")->capture_default_str();
  c->add_option("--seed-start", o->seed_start, "first evaluation seed")->capture_default_str();
  c->add_option("--dataset", o->dataset, "refuse seeds this dataset was collected with");
  c->add_option("--jobs", o->jobs, "worker processes")->capture_default_str();
  c->add_option("--threads", o->threads, "torch threads per worker")->capture_default_str();
  c->add_option("--ticks", o->ticks, "episode length (0: the task's)")->capture_default_str();
  c->add_option("--videos", o->videos, "rollouts of the first checkpoint saved as video")
      ->capture_default_str();
  c->add_option("--temporal-ensemble", o->ensemble,
                "temporal ensembling with this coefficient (n_action_steps becomes 1)");
  c->add_option("--n-action-steps", o->n_action_steps, "actions played per inference");
  c->add_option("--out", o->out)->capture_default_str();
  c->add_option("--worker", o->worker)->group("");  // internal: one worker's share
  c->add_flag("--json", o->json_out, "print the report as JSON");
  c->callback([o] { run_subcommand("eval", [&] { return run_eval(*o); }); });
}

}  // namespace avaloha::cli
