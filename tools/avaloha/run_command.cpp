// `avaloha run --config FILE`: the host loop from a config file. Today the backend is the
// in-process simulation (lockstep); the controller holds or replays; the run writes its
// trajectory and timing. Ctrl-C finishes the tick in flight, then saves.
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "common.hpp"
#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "sim/robot.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::atomic<bool> g_stop{false};
void on_sigint(int) {
  g_stop.store(true);
}

// Keeps every tick in memory (preallocated), written out after the loop.
class MemoryRecorder final : public host::TickSink {
 public:
  explicit MemoryRecorder(std::size_t capacity) { rows_.reserve(capacity); }
  void on_tick(const host::TickRecord& r) noexcept override {
    if (rows_.size() < rows_.capacity())
      rows_.push_back(r);
    else
      ++dropped_;
  }
  const std::vector<host::TickRecord>& rows() const { return rows_; }
  std::size_t dropped() const { return dropped_; }

 private:
  std::vector<host::TickRecord> rows_;
  std::size_t dropped_ = 0;
};

template <class T>
T get(const json& j, const char* key, T fallback, const std::string& where) {
  if (!j.contains(key)) return fallback;
  try {
    return j.at(key).get<T>();
  } catch (const json::exception&) {
    throw UsageError(where + ": '" + key + "' has the wrong type (" + j.at(key).dump() + ")");
  }
}

json histogram_json(const host::Histogram& h) {
  return {{"count", h.count()},
          {"p50_us", h.percentile(0.5) / 1e3},
          {"p99_us", h.percentile(0.99) / 1e3},
          {"max_us", h.max() / 1e3},
          {"mean_us", h.mean() / 1e3}};
}

int run(const std::string& config_path, bool as_json) {
  std::ifstream f(config_path);
  if (!f) throw UsageError("--config: cannot read " + config_path);
  json cfg;
  try {
    cfg = json::parse(f);
  } catch (const json::parse_error& e) {
    throw UsageError(config_path + " is not valid JSON: " + e.what());
  }
  const std::string where = config_path;
  const auto backend = get<std::string>(cfg, "backend", "sim", where);
  if (backend != "sim")
    throw UsageError(
        where + ": backend '" + backend +
        "' is not available yet; use \"sim\" (firmware-sim and hardware arrive with issue 5)");
  sim::SimRobotOptions so;
  so.task = get<std::string>(cfg, "task", so.task, where);
  so.seed = get<std::uint64_t>(cfg, "seed", 0, where);
  const json cams = cfg.value("cameras", json::object());
  so.render = get<bool>(cams, "render", false, where + " cameras");
  so.width = get<int>(cams, "width", 320, where + " cameras");
  so.height = get<int>(cams, "height", 240, where + " cameras");
  if (so.width < 16 || so.height < 16 || so.width > 1280 || so.height > 960)
    throw UsageError(where + ": cameras.width/height must be 16..1280 / 16..960");
  const auto ticks = get<std::int64_t>(cfg, "ticks", 0, where);
  if (ticks < 0)
    throw UsageError(where + ": ticks must be >= 0 (0: until the controller finishes)");
  const std::string out = get<std::string>(cfg, "out", "out/run", where);
  const json ctl = cfg.value("controller", json::object({{"type", "hold"}}));
  const auto type = get<std::string>(ctl, "type", "hold", where + " controller");
  std::unique_ptr<host::Controller> controller;
  if (type == "hold") {
    if (ticks == 0) throw UsageError(where + ": a hold run needs ticks > 0");
    controller = std::make_unique<host::HoldController>();
  } else if (type == "replay") {
    controller = std::make_unique<host::ReplayController>(
        read_number_rows(get<std::string>(ctl, "actions", "", where + " controller")));
  } else {
    throw UsageError(where + ": controller.type '" + type + "': use hold or replay");
  }

  sim::SimRobot robot(so);
  host::LoopConfig lc;
  lc.period_ns = static_cast<std::int64_t>(std::llround(robot.control_period() * 1e9));
  lc.max_ticks = ticks;
  lc.max_step = get<double>(cfg, "max_step_rad", lc.max_step, where);
  MemoryRecorder recorder(ticks > 0 ? static_cast<std::size_t>(ticks) : 100000);
  host::Loop loop(lc, robot.arms(), robot.cameras(), robot.clock(), *controller, &recorder);
  g_stop = false;
  auto previous = std::signal(SIGINT, on_sigint);
  const hal::MonotonicClock wall;
  const std::int64_t started = wall.now_ns();
  const host::StopReason reason = loop.run(&g_stop);
  const double wall_s = static_cast<double>(wall.now_ns() - started) / 1e9;
  std::signal(SIGINT, previous);

  fs::create_directories(out);
  const auto traj = fs::path(out) / "trajectory.csv";
  {
    std::ofstream csv(traj);
    csv.precision(17);
    csv << "tick,t";
    const int n = recorder.rows().empty() ? 0 : recorder.rows()[0].joints;
    std::vector<std::string> names;
    for (hal::Arm* a : robot.arms())
      for (int j = 0; j < a->joint_count(); ++j)
        names.emplace_back(a->joint_name(j));
    for (const auto& nm : names)
      csv << ",q_" << nm;
    for (const auto& nm : names)
      csv << ",cmd_" << nm;
    csv << "\n";
    for (const auto& r : recorder.rows()) {
      csv << r.tick << "," << r.now_ns / 1e9;
      for (int k = 0; k < n; ++k)
        csv << "," << r.position[k];
      for (int k = 0; k < n; ++k)
        csv << "," << r.command[k];
      csv << "\n";
    }
  }
  const auto& t = loop.timing();
  json stages = json::object();
  for (int s = 0; s < host::kStageCount; ++s)
    if (t.stages[s].count())
      stages[std::string(host::stage_name(static_cast<host::Stage>(s)))] =
          histogram_json(t.stages[s]);
  const auto& sc = loop.safety();
  const double sim_s = static_cast<double>(t.ticks) * robot.control_period();
  const json report = {{"backend", backend},
                       {"task", so.task},
                       {"seed", so.seed},
                       {"controller", controller->name()},
                       {"stop", host::stop_reason_name(reason)},
                       {"why", loop.why()},
                       {"ticks", t.ticks},
                       {"period_ms", lc.period_ns / 1e6},
                       {"cameras_rendered", robot.cameras().size()},
                       {"real_time_factor", wall_s > 0 ? sim_s / wall_s : 0.0},
                       {"overruns", t.overruns},
                       {"safety",
                        {{"non_finite_commands", sc.non_finite_commands},
                         {"limit_clips", sc.limit_clips},
                         {"step_clips", sc.step_clips},
                         {"watchdog_holds", sc.watchdog_holds},
                         {"stale_reads", sc.stale_reads},
                         {"stale_frames", sc.stale_frames}}},
                       {"stages", stages},
                       {"trajectory", traj.string()},
                       {"dropped_records", recorder.dropped()}};
  std::ofstream(fs::path(out) / "timing.json") << report.dump(2) << "\n";
  if (as_json) {
    print_json(report);
  } else {
    std::cout << "avaloha run: " << t.ticks << " ticks of " << lc.period_ns / 1e6 << " ms ("
              << so.task << ", seed " << so.seed << ", " << controller->name()
              << "), stopped: " << host::stop_reason_name(reason)
              << (loop.why().empty() ? "" : " (" + loop.why() + ")") << "\n";
    std::cout << "  stage           p50 us    p99 us    max us\n";
    for (int s = 0; s < host::kStageCount; ++s) {
      const auto& h = t.stages[s];
      if (!h.count()) continue;
      char line[96];
      std::snprintf(line, sizeof line, "  %-12s %9.1f %9.1f %9.1f\n",
                    std::string(host::stage_name(static_cast<host::Stage>(s))).c_str(),
                    h.percentile(0.5) / 1e3, h.percentile(0.99) / 1e3, h.max() / 1e3);
      std::cout << line;
    }
    std::cout << "  " << report["real_time_factor"].get<double>() << "x real time; wrote "
              << traj.string() << " and " << (fs::path(out) / "timing.json").string() << "\n";
  }
  const bool ok = reason == host::StopReason::kTicksDone ||
                  reason == host::StopReason::kControllerFinished ||
                  reason == host::StopReason::kStopRequested;
  if (!ok)
    std::cerr << "avaloha run: stopped: " << host::stop_reason_name(reason) << ": " << loop.why()
              << "\n";
  return ok ? 0 : 1;
}

}  // namespace

void register_run(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto js = std::make_shared<bool>(false);
  auto* r = app.add_subcommand(
      "run", "run the host loop from a config file (today: the simulated backend)");
  r->add_option("--config", *config,
                "JSON config: backend, task, seed, ticks, controller, cameras, out")
      ->required();
  r->add_flag("--json", *js, "print the run report as JSON");
  r->callback([config, js] {
    int rc = 0;
    try {
      rc = run(*config, *js);
    } catch (const UsageError& e) {
      std::cerr << "avaloha run: " << e.what() << "\n";
      rc = 2;
    } catch (const sim::SimError& e) {
      std::cerr << "avaloha run: " << e.what() << "\n";
      rc = 2;
    }
    throw CLI::RuntimeError(rc);
  });
}

}  // namespace avaloha::cli
