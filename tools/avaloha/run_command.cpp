// `avaloha run --config FILE`: a session from a run config (app/session.hpp) on any backend; prints
// the loop's report. Ctrl-C finishes the tick in flight, saves, and turns torque off.
#include <iostream>

#include "app/session.hpp"
#include "app/timing_report.hpp"
#include "common.hpp"
#include "run_command.hpp"

#include "app/episode_formats.hpp"

namespace avaloha::cli {

void print_run_summary(const app::RunReport& r, const host::LoopTiming& t) {
  const auto& j = r.json;
  std::cout << "avaloha run: " << r.ticks << " ticks of " << j.value("period_ms", 0.0) << " ms ("
            << j.value("backend", "") << ", " << j.value("task", "") << ", seed "
            << j.value("seed", std::uint64_t{0}) << ", " << j.value("controller", "")
            << "), stopped: " << host::stop_reason_name(r.stop)
            << (r.why.empty() ? "" : " (" + r.why + ")") << "\n";
  app::print_stages(std::cout, t);
  std::cout << "  " << j.value("real_time_factor", 0.0) << "x real time";
  if (!r.trajectory.empty()) std::cout << "; wrote " << r.trajectory << " and " << r.timing_file;
  std::cout << "\n";
  if (!r.episode_path.empty())
    std::cout << "  episode: " << r.episode_path << " (" << r.recorded_ticks << " ticks)\n";
  if (!r.black_box.empty()) std::cout << "  black box: " << r.black_box << "\n";
}

int finish_run(const app::RunReport& r, const char* command) {
  const std::string me = std::string("avaloha ") + command + ": ";
  if (r.json.contains("realtime"))
    for (const auto& line : r.json["realtime"].value("refused", nlohmann::json::array()))
      std::cerr << me << "realtime: refused " << line.get<std::string>() << "\n";
  if (!r.episode_error.empty()) std::cerr << me << "episode: " << r.episode_error << "\n";
  for (const auto& e : r.file_errors)
    std::cerr << me << e << "\n";
  // What stops a run before its first tick is what it was given (a port, an arm, a checkpoint
  // that does not fit): bad input, exit 2, as for errors found while reading the config.
  if (r.stop == host::StopReason::kStartFailed) {
    std::cerr << me << "could not start: " << r.why << "\n";
    return 2;
  }
  const bool loop_ok = r.stop == host::StopReason::kTicksDone ||
                       r.stop == host::StopReason::kControllerFinished ||
                       r.stop == host::StopReason::kStopRequested;
  if (!loop_ok && r.stop != host::StopReason::kSinkFailed)
    std::cerr << me << "stopped: " << host::stop_reason_name(r.stop) << ": " << r.why
              << (r.black_box.empty() ? "" : "; the last ticks are in " + r.black_box) << "\n";
  return r.ok ? 0 : 1;
}

int program_for(const app::RunConfig& config) {
  if (config.controller.type == app::ControllerType::kAct &&
      !app::has_controller(app::ControllerType::kAct))
    return static_cast<int>(Program::kLearn);
  if (!config.cameras.devices.empty() && !app::has_camera_opener())
    return static_cast<int>(Program::kMedia);
  // A LeRobot dataset is written through FFmpeg's encoders, which avaloha-media links.
  if (!config.record.episode.empty() && !app::has_episode_format(config.record.format))
    return static_cast<int>(Program::kMedia);
  return -1;
}

int run_session(const app::RunConfig& config, const std::string& where, bool as_json,
                app::SessionHooks* hooks, bool print_summary) {
  // A config that needs libtorch (act) or a camera backend runs in the program that has it.
  if (const int p = program_for(config); p >= 0) return exec_program(static_cast<Program>(p));
  app::Session session(config, where, hooks);
  std::optional<StopOnSignal> stop_on_signal(std::in_place);
  const app::RunReport r = session.run(&stop_on_signal->flag());
  stop_on_signal.reset();
  if (as_json)
    print_json(r.json);
  else if (print_summary && r.stop != host::StopReason::kStartFailed)
    print_run_summary(r, session.loop().timing());
  return finish_run(r);
}

void register_run(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto js = std::make_shared<bool>(false);
  auto* r = app.add_subcommand(
      "run",
      "run the host loop from a config file: backend sim (in-process MuJoCo), hil "
      "(firmware-sim with MuJoCo behind the servos) or dxl (Dynamixel arms)");
  r->add_option("--config", *config,
                "JSON config: backend, task, seed, ticks, period_ms, controller (hold, replay, "
                "look_at, scripted, wave, act), cameras, ik, record, realtime, arms (dxl), "
                "firmware_sim (hil), out; see tools/configs/")
      ->required();
  r->add_flag("--json", *js, "print the run report as JSON");
  r->callback([config, js] {
    run_subcommand("run", [&] {
      return run_session(app::RunConfig::load(*config), *config, *js, nullptr, true);
    });
  });
}

}  // namespace avaloha::cli
