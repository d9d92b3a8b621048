// `avaloha sweep plan|run|status|report|unit FILE`: the paper's experiment (tasks x camera
// configurations: collect, train, eval, report) from one sweep file, here or on Slurm.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>

#include "app/sweep.hpp"
#include "common.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct Options {
  std::string file, executor = "local", sbatch = "sbatch", stage, id;
  int jobs = 0, index = -1, submission = 0;
  bool json_out = false, srun = false;
};

app::UnitLauncher launcher(bool srun) {
  std::error_code ec;
  const auto self = fs::read_symlink("/proc/self/exe", ec);
  app::UnitLauncher l;
  l.avaloha = ((ec ? fs::path(".") : self.parent_path()) / "avaloha").string();
  l.use_srun = srun;
  return l;
}

const char* state_name(app::UnitState s) {
  return s == app::UnitState::kDone ? "done" : s == app::UnitState::kFailed ? "FAILED" : "to do";
}

std::string duration(double s) {
  char b[32];
  if (s < 0) return "?";
  if (s < 90)
    std::snprintf(b, sizeof b, "%.0f s", s);
  else if (s < 5400)
    std::snprintf(b, sizeof b, "%.1f min", s / 60);
  else
    std::snprintf(b, sizeof b, "%.1f h", s / 3600);
  return b;
}

int run_plan(const Options& o) {
  const auto spec = app::read_sweep(o.file);
  const auto units = app::plan_sweep(spec);
  const auto missing = app::sweep_missing_programs(spec);
  if (o.json_out) {
    json out = json::array();
    for (const auto& u : units)
      out.push_back({{"id", u.id},
                     {"stage", u.stage},
                     {"variant", u.variant},
                     {"state", state_name(app::unit_state(spec, u))},
                     {"args", u.args},
                     {"dir", u.dir},
                     {"deps", u.deps},
                     {"ranks", u.ranks}});
    print_json({{"sweep", spec.file},
                {"out", spec.out},
                {"estimated_gpu_hours", spec.estimated_gpu_hours},
                {"missing", missing},
                {"units", out}});
    return missing.empty() ? 0 : 2;
  }
  std::cout << "sweep " << spec.name << " (" << spec.file << ") -> " << spec.out << "\n";
  if (spec.estimated_gpu_hours > 0)
    std::cout << "  the file estimates " << spec.estimated_gpu_hours
              << " GPU-hours for all of it\n";
  int todo = 0;
  for (const auto& stage : app::sweep_stages(spec)) {
    int n = 0, done = 0;
    for (const auto& u : units)
      if (u.stage == stage) {
        ++n;
        done += app::unit_state(spec, u) == app::UnitState::kDone;
      }
    std::cout << "  " << stage << ": " << done << "/" << n << " done\n";
    for (const auto& u : units) {
      if (u.stage != stage) continue;
      const auto st = app::unit_state(spec, u);
      todo += st != app::UnitState::kDone;
      std::cout << "    [" << state_name(st) << "] " << u.id << ": avaloha";
      for (const auto& a : u.args)
        std::cout << " " << a;
      std::cout << "\n";
    }
  }
  std::cout << todo << " unit(s) to run; `avaloha sweep run " << o.file << "` runs them\n";
  for (const auto& m : missing)
    std::cerr << "avaloha sweep plan: " << m << "\n";
  return missing.empty() ? 0 : 2;
}

int run_run(const Options& o) {
  const auto spec = app::read_sweep(o.file);
  // Refused before anything runs: a sweep that would collect for hours, then fail every training.
  if (const auto missing = app::sweep_missing_programs(spec); !missing.empty())
    throw UsageError(missing.front());
  if (o.executor == "slurm") {
    const auto submitted = app::submit_sweep_slurm(spec, launcher(false), o.sbatch);
    const auto& jobs = submitted.jobs;
    json j = json::object();
    for (const auto& [stage, id] : jobs)
      j[stage] = id;
    if (o.json_out) {
      print_json({{"executor", "slurm"},
                  {"submission", submitted.number},
                  {"jobs", j},
                  {"cancelled", submitted.cancelled}});
    } else {
      for (const auto& id : submitted.cancelled)
        std::cout << "  cancelled job " << id
                  << " of an earlier submission: it could never run (DependencyNeverSatisfied)\n";
      if (jobs.empty())
        std::cout << "avaloha sweep: every unit is done; nothing submitted\n";
      else
        std::cout << "submission " << submitted.number << ":\n";
      for (const auto& [stage, id] : jobs)
        std::cout << "  " << stage << ": job " << id << "\n";
      std::cout << "`avaloha sweep status " << o.file << "` follows them\n";
    }
    return 0;
  }
  if (o.executor != "local") throw UsageError("--executor " + o.executor + ": use local or slurm");
  // Ctrl-C reaches the units too (one process group): they stop their own way (training writes a
  // checkpoint) and no new one starts; `avaloha sweep run` again continues.
  StopOnSignal stop;
  const int failed = app::run_sweep_local(
      spec, launcher(false), o.jobs,
      [&](const app::SweepProgress& p) {
        if (o.json_out) return;
        std::fprintf(stderr, "%s: %d/%d done, %d failed, %d skipped, %s, %s left: %s\n",
                     p.stage.c_str(), p.done, p.total, p.failed, p.skipped,
                     duration(p.elapsed_s).c_str(), duration(p.left_s).c_str(), p.last.c_str());
      },
      &stop.flag());
  const auto status = app::sweep_status(spec, false);
  if (o.json_out) {
    print_json({{"executor", "local"}, {"not_done", failed}, {"status", status}});
  } else {
    for (const auto& u : status["units"])
      if (u["state"] == "failed")
        std::cout << "FAILED " << u["id"].get<std::string>() << " (log "
                  << u.value("log", std::string()) << "):\n"
                  << u.value("log_tail", std::string());
    if (!stop.requested())
      std::cout << "avaloha sweep: "
                << (failed == 0 ? "every unit done"
                                : std::to_string(failed) + " unit(s) failed or could not run")
                << "; report: " << (fs::path(spec.out) / "report" / "table.md").string() << "\n";
  }
  if (stop.requested()) {
    std::cout << "avaloha sweep: stopped; `avaloha sweep run " << o.file << "` continues\n";
    return 130;
  }
  return failed == 0 ? 0 : 1;
}

int run_status(const Options& o) {
  const auto spec = app::read_sweep(o.file);
  const auto st = app::sweep_status(spec, true);
  if (o.json_out) {
    print_json(st);
    return 0;
  }
  for (const auto& [stage, counts] : st["stages"].items()) {
    std::cout << "  " << stage << ":";
    for (const auto& [state, n] : counts.items())
      std::cout << " " << n.get<int>() << " " << state;
    std::cout << "\n";
  }
  for (const auto& u : st["units"])
    if (u["state"] == "failed")
      std::cout << "FAILED " << u["id"].get<std::string>() << ":\n" << u.value("log_tail", "");
  if (st.contains("slurm"))
    std::cout << "slurm (squeue):\n"
              << st["slurm"]["squeue"].get<std::string>() << "slurm (sacct):\n"
              << st["slurm"]["sacct"].get<std::string>();
  return 0;
}

int run_report(const Options& o) {
  const auto spec = app::read_sweep(o.file);
  auto r = app::write_sweep_report(spec);
  if (o.json_out) {
    r.erase("markdown");
    print_json(r);
  } else {
    std::cout << r["markdown"].get<std::string>() << "\n(" << r["table"].get<std::string>() << ", "
              << r["csv"].get<std::string>() << ", plots:";
    for (const auto& p : r["plots"])
      std::cout << " " << p.get<std::string>();
    std::cout << ")\n";
  }
  return 0;
}

int run_unit_command(const Options& o) {
  const auto spec = app::read_sweep(o.file);
  app::SweepUnit unit;
  if (!o.id.empty()) {
    bool found = false;
    for (const auto& u : app::plan_sweep(spec))
      if (u.id == o.id) {
        unit = u;
        found = true;
      }
    if (!found) throw UsageError("--id " + o.id + ": no such unit in " + spec.file);
  } else if (!o.stage.empty() && o.index >= 0) {
    unit = app::slurm_unit(spec, o.stage, o.index, o.submission);
  } else {
    throw UsageError("give --id ID, or --stage S --index N (a Slurm array task)");
  }
  const bool done = app::run_unit(spec, unit, launcher(o.srun));
  std::cout << unit.id << ": " << (done ? "done" : "not done (see avaloha sweep status)") << "\n";
  // A failure is recorded; the exit stays 0 so the stages after it run for the other cells.
  return 0;
}

}  // namespace

void register_sweep(CLI::App& app) {
  auto o = std::make_shared<Options>();
  auto* sw = app.add_subcommand("sweep", summary("sweep"));
  sw->require_subcommand(1);
  auto add = [&](const char* name, const char* help, auto body) {
    auto* c = sw->add_subcommand(name, help);
    c->add_option("file", o->file, "the sweep file (JSON)")->required();
    c->add_flag("--json", o->json_out, "print as JSON");
    c->callback([o, body, name] {
      run_subcommand((std::string("sweep ") + name).c_str(), [&] { return body(*o); });
    });
    return c;
  };
  add("plan",
      "the units (collect per task with its 2-arm re-render, train and eval per cell, "
      "report) and which are done",
      run_plan);
  auto* run = add("run",
                  "run what is missing: here (a process pool) or on Slurm (job arrays per "
                  "stage, with dependencies)",
                  run_run);
  run->add_option("--executor", o->executor, "local or slurm")->capture_default_str();
  run->add_option("--jobs", o->jobs, "local: units at a time (0: cores / the stage's cpus)");
  run->add_option("--sbatch", o->sbatch, "slurm: the sbatch command")->capture_default_str();
  add("status",
      "every unit's state, failures with their logs, and squeue / sacct for a Slurm "
      "submission",
      run_status);
  add("report",
      "the paper's table: each stage's success rate with a 95 % interval per task and "
      "configuration (Markdown, CSV, a plot per task) and the sweep's cost",
      run_report);
  auto* unit = add("unit", "run one unit (what a Slurm array task runs)", run_unit_command);
  unit->add_option("--id", o->id, "the unit's id (avaloha sweep plan lists them)");
  unit->add_option("--stage", o->stage,
                   "with --index: line N of OUT/slurm/submission_S/<stage>.units");
  unit->add_option("--index", o->index);
  unit->add_option("--submission", o->submission,
                   "with --stage: the submission S whose list it is (0: an unnumbered one)");
  unit->add_flag("--srun", o->srun, "launch a multi-rank unit through srun");
}

}  // namespace avaloha::cli
