// The paper's experiment as a sweep: tasks x camera configurations, each a dataset, a trained ACT
// policy and an evaluation, as units that are `avaloha` command lines; resumable, retried, run
// here (a process pool) or on Slurm (job arrays per stage), reported as the paper's table.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace avaloha::app {

struct SweepResources {
  int cpus = 2;
  double mem_gb = 4;
  int gpus = 0;
  int time_min = 60;
};

struct SweepSpec {
  std::string file;  // where it was read from (units name it)
  std::string name, out;
  std::uint64_t seed = 0;  // every unit's seed derives from it
  std::vector<std::string> tasks, configurations;
  // collect
  int episodes = 30;
  std::string cameras = "96x128";
  std::uint64_t first_seed = 0;
  // train
  std::string preset = "small", image = "96x128";
  int steps = 4000, batch = 8, chunk = 50, checkpoint_every = 1000, threads = 2, ranks = 1;
  double lr = 1e-4, lr_backbone = 1e-4;
  double dropout = -1;         // < 0: the preset's
  std::string device = "cpu";  // cuda with a CUDA build of libtorch
  // Who trains: "avaloha" (ours, libtorch) or "lerobot" (LeRobot's lerobot-train, the command
  // below with the cluster's Python, on the episodes exported with each configuration's cameras;
  // its checkpoints evaluated by our C++ policy).
  std::string trainer = "avaloha";
  std::string lerobot_train = "lerobot-train";  // words: the command
  std::vector<std::string> lerobot_args;        // more arguments for every training
  std::string codec = "av1";                    // the export's videos (LeRobot's default)
  // eval
  int eval_episodes = 30, eval_jobs = 2, eval_ticks = 0;
  std::uint64_t eval_seed_start = 100000;
  int retries = 2;
  std::map<std::string, SweepResources> resources;  // collect, train, eval, report
  std::string slurm_partition, slurm_account;
  std::vector<std::string> slurm_extra;  // more #SBATCH lines, as written
  double estimated_gpu_hours = 0;        // what the file says a full run costs (informational)
  // DAgger rounds (the "dagger" key; 0 rounds: none). Per cell, round k collects
  // `dagger_episodes` episodes with round k-1's policy driving and the demonstrator correcting
  // (seeds from dagger_first_seed, dagger_attempts a round: an episode the demonstrator does not
  // finish is left out, as a failed demonstration is), then trains on the demonstrations and
  // every round so far; beside it plain behaviour cloning trains on the demonstrations plus
  // scripted ones collected until they hold the same demonstrated ticks (seeds from
  // matched_first_seed, the same for every round: round k's set holds round k-1's).
  int dagger_rounds = 0, dagger_episodes = 10;
  int dagger_attempts = 0;  // a round's attempts at most; 0: 5 x dagger_episodes
  std::uint64_t dagger_first_seed = 20000, matched_first_seed = 50000;
  double stall_s = 6, lost_s = 0.5;
  std::int64_t dagger_max_ticks = 1500;
  std::string labels = "operator";  // operator | all | weighted (avaloha train --labels)
  double policy_weight = 0.1;       // weighted: the policy's ticks' weight

  const SweepResources& resources_of(const std::string& stage) const;
  // The cap on round k's matched demonstrations (every DAgger tick the demonstrator's, each
  // demonstration at least 100 ticks).
  int matched_cap(int round) const;
  int dagger_attempts_per_round() const noexcept {
    return dagger_attempts > 0 ? dagger_attempts : 5 * dagger_episodes;
  }
};

// Reads a sweep file (JSON); throws ConfigError naming the file and the key.
SweepSpec read_sweep(const std::string& path);

// A unit: one `avaloha` command line that writes only into its own folder.
struct SweepUnit {
  std::string id;     // "train:thread_needle:AV+Static"
  std::string stage;  // collect, train, [dagger1, match1, train1, ...], eval, report
  std::string task, configuration;
  std::string variant;  // "": the cell's policy (round 0); "dagger<k>", "bc<k>": round k's
  std::vector<std::string> datasets;  // train and eval: the folders its policy learns from
  std::vector<std::string> args;      // after `avaloha`
  std::string dir;                    // its folder
  std::vector<std::string> deps;      // ids that must be done first
  int ranks = 1;                      // training processes (c10d) for a train unit
};
std::vector<SweepUnit> plan_sweep(const SweepSpec& spec);
// What this machine lacks to run the sweep, one line each, by name (lerobot-train for the
// lerobot trainer); empty when nothing is missing.
std::vector<std::string> sweep_missing_programs(const SweepSpec& spec);
// The stages in order: collect, train, then per DAgger round dagger<k> (the policy corrected),
// match<k> (the matched demonstrations) and train<k>, then eval, report.
std::vector<std::string> sweep_stages(const SweepSpec& spec);
// What a stage does (collect, train, eval or report): its resources and its outputs.
std::string stage_kind(const std::string& stage);

enum class UnitState { kPending, kDone, kFailed };
UnitState unit_state(const SweepSpec& spec, const SweepUnit& unit);
std::string unit_log(const SweepSpec& spec, const SweepUnit& unit);
nlohmann::json unit_record(const SweepSpec& spec, const SweepUnit& unit);  // done/failed marker

// How a unit's command is launched: `avaloha` (this program's sibling) and, for a train unit with
// several ranks, one process per rank (local) or srun (Slurm).
struct UnitLauncher {
  std::string avaloha;    // path of the avaloha program
  bool use_srun = false;  // multi-rank units through srun (inside a Slurm allocation)
};

// Runs one unit unless it is done: up to 1 + retries attempts, its output in its log; at the end
// a done marker (written whole, then renamed) or a failed one with the log's tail. Returns
// whether it is done. A unit whose dependencies are not done is not started (false).
// With `stop` set after an attempt (Ctrl-C), no retry and no failed marker: it is run again next
// time.
bool run_unit(const SweepSpec& spec, const SweepUnit& unit, const UnitLauncher& launcher,
              const std::atomic<bool>* stop = nullptr);

struct SweepProgress {
  std::string stage;
  int done = 0, failed = 0, skipped = 0, total = 0;
  double elapsed_s = 0, left_s = -1;  // left_s < 0: unknown yet
  std::string last;                   // the unit that just ended and how
};
// Runs what is missing, stage after stage, `jobs` units at a time (0: cores / the stage's cpus).
// With `stop` set (Ctrl-C) no new unit starts; the running ones end as their commands do on the
// same signal (training writes a checkpoint). Returns the number of units not done.
int run_sweep_local(const SweepSpec& spec, const UnitLauncher& launcher, int jobs,
                    const std::function<void(const SweepProgress&)>& progress,
                    const std::atomic<bool>* stop = nullptr);

// Slurm: per stage an sbatch array of the units not yet done, each after the stage before
// (--dependency=afterok; a unit that fails after its retries records it and exits 0, so the rest
// goes on), resources from the file, --requeue. Each submission is numbered and keeps its own
// unit lists (OUT/slurm/submission_N/<stage>.units, never rewritten: a requeued task of an
// earlier submission runs the unit it was given); OUT/slurm/jobs.json lists every submission.
// Before submitting, the earlier submissions' jobs are asked of squeue: any that can still run
// refuse this one (ConfigError naming them); those that never can (a dependency that failed or
// was cancelled: DependencyNeverSatisfied) are cancelled. `sbatch` is the command (a path or
// "sbatch"); squeue and scancel are taken from beside it.
struct SlurmSubmission {
  int number = 0;                           // 0: nothing was left to submit
  std::map<std::string, std::string> jobs;  // stage -> job id
  std::vector<std::string> cancelled;       // earlier jobs that could never run
};
SlurmSubmission submit_sweep_slurm(const SweepSpec& spec, const UnitLauncher& launcher,
                                   const std::string& sbatch = "sbatch");
// The unit of an array task: line `index` of submission `submission`'s <stage>.units (0: the
// list of a submission from before they were numbered, OUT/slurm/<stage>.units).
SweepUnit slurm_unit(const SweepSpec& spec, const std::string& stage, int index,
                     int submission = 0);

// Every unit's state, and for a Slurm submission what squeue / sacct say of its jobs.
nlohmann::json sweep_status(const SweepSpec& spec, bool ask_slurm);

// The paper's table: per task and configuration (and DAgger round), every stage's success rate
// with a 95 % Wilson interval and the demonstrated ticks it learnt from; the sweep's cost. Writes
// OUT/report/{table.md, table.csv, <task>.png, report.json}.
nlohmann::json write_sweep_report(const SweepSpec& spec);

// 95 % Wilson score interval of k successes in n, in percent.
std::pair<double, double> wilson_interval(int k, int n);

}  // namespace avaloha::app
