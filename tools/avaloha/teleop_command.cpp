// `avaloha teleop --config FILE`: a teleoperation session (app/session.hpp with the teleop
// controller) on any backend: waits for the start gesture, records, stops on the stop gesture,
// saves; prints the operator's status as it changes and the episode at the end.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>

#include "app/session.hpp"
#include "app/teleop_inputs.hpp"
#include "app/teleop_sessions.hpp"
#include "common.hpp"
#include "run_command.hpp"
#include "teleop_command.hpp"
#include "teleop_status.hpp"

namespace avaloha::cli {

namespace {

namespace tp = host::teleop;
namespace fs = std::filesystem;

BrowserFactory& browser_factory() {
  static BrowserFactory f;
  return f;
}

// One session: one episode. Returns the exit code of it; `phase` says how it ended.
int one_episode(const app::RunConfig& config, const std::string& where, bool as_json,
                bool status_lines, tp::Source* source, const std::atomic<bool>& stop, int episode,
                const std::string& label, tp::Phase& phase, BrowserFrontEnd* browser = nullptr) {
  // A headset page that closes mid-episode is the browser's way to end: a safe stop, not an
  // error (the episode is kept either way).
  app::Session session(config, where, browser ? &browser->hooks() : nullptr, {}, source);
  app::RunReport r;
  {
    StatusPrinter printer(*session.teleop(), session, episode, status_lines);
    if (browser) browser->attach(&session, episode);
    r = session.run(&stop);
    if (browser) browser->attach(nullptr, 0);
  }
  const auto& st = session.teleop()->status();
  phase = st.phase;
  if (as_json) {
    print_json(r.json);
  } else if (r.stop != host::StopReason::kStartFailed) {
    std::cout << "avaloha teleop: " << label << tp::phase_name(st.phase) << " after " << r.ticks
              << " ticks; " << st.gate.accepted << " messages taken, " << st.gate.rejected()
              << " turned away (non-finite " << st.gate.non_finite << ", out of order "
              << st.gate.out_of_order << ", jumps " << st.gate.jumps << ", out of range "
              << st.gate.out_of_range << "), " << st.stale_ticks << " ticks held on stale input\n";
    if (r.stage >= 0)
      std::cout << "  stage " << r.stage
                << (r.max_stage >= 0 ? " of " + std::to_string(r.max_stage) : "") << "\n";
    if (!r.episode_path.empty())
      std::cout << "  episode: " << r.episode_path << " (" << r.recorded_ticks
                << " ticks, from loop tick " << session.teleop()->first_recorded_tick() << ")\n";
    if (browser && r.json.contains("browser")) {
      const auto& b = r.json["browser"];
      const auto& v = b["video"]["capture_to_decoded_ms"];
      const auto& p = b["pose"]["sent_to_received_ms"];
      std::cout << "  headset: " << b["video"]["frames_reported"].get<std::int64_t>()
                << " frames shown, capture->decoded p50 " << v["p50"].get<double>() << " ms p99 "
                << v["p99"].get<double>() << " ms; " << p["n"].get<std::int64_t>()
                << " poses, sent->received p50 " << p["p50"].get<double>() << " ms\n";
    }
  }
  const int code = finish_run(r, "teleop");
  if (code != 0) return code;
  if (st.phase == tp::Phase::kWaiting && !config.record.episode.empty() && !stop.load() &&
      !(browser && browser->page_gone())) {
    if (st.starts_refused > 0)
      std::cerr << "avaloha teleop: no episode: the start was asked " << st.starts_refused
                << " times while not ready (the head not level with the camera, or the leaders "
                   "out of sync with their followers; the status shows which and by how much)\n";
    else
      std::cerr << "avaloha teleop: no episode: the start gesture never came ("
                << (st.input ? "press A (Enter on the desktop page), or squeeze both leader "
                               "grippers"
                             : "no input arrived")
                << ")\n";
    return 1;
  }
  if (st.phase == tp::Phase::kLost && browser && browser->page_gone()) {
    std::cerr << "avaloha teleop: the headset page closed mid-episode: stopped safe, the arms "
                 "deactivated; what ran is kept\n";
    return 0;
  }
  if (st.phase == tp::Phase::kLost) {
    std::cerr << "avaloha teleop: the input went quiet for over "
              << config.controller.teleop.stop_ms << " ms: stopped safe; what ran is kept\n";
    return 1;
  }
  return 0;
}

// `episodes` sessions in a row from one source, the task reset between them (seed + n on sim):
// a trace of several episodes plays one a session; the browser's page drives them until they
// are done, Ctrl-C, or the page has gone.
int run_episodes(app::RunConfig config, const std::string& where, bool as_json, bool status_lines,
                 int episodes, tp::Source* source, tp::TraceSource* trace,
                 BrowserFrontEnd* browser) {
  StopOnSignal stop;
  const std::uint64_t seed = config.seed;
  const bool numbered = episodes > 1 || browser;
  int saved = 0;
  for (int n = 0; n < episodes; ++n) {
    config.seed = seed + static_cast<std::uint64_t>(n);
    tp::Phase phase = tp::Phase::kWaiting;
    const std::string label =
        !numbered ? ""
        : browser ? "episode " + std::to_string(n + 1) + ": "
                  : "episode " + std::to_string(n + 1) + " of " + std::to_string(episodes) + ": ";
    const int code = one_episode(config, where, as_json, status_lines, source, stop.flag(),
                                 numbered ? n + 1 : 0, label, phase, browser);
    if (phase == tp::Phase::kSaved || phase == tp::Phase::kLost) ++saved;
    if (browser && browser->page_gone()) {
      if (!as_json)
        std::cout << "avaloha teleop: the headset page has gone: stopped, the arms deactivated\n";
      return phase == tp::Phase::kWaiting ? 0 : code;  // nothing started: nothing lost
    }
    if (code != 0) return code;
    if (stop.flag().load() || (!browser && (!trace || trace->ended()))) break;
    if (trace) trace->rebase(trace->next_arrival());  // the next episode from its tick 0
  }
  if (numbered && !as_json)
    std::cout << "avaloha teleop: " << saved << " episode" << (saved == 1 ? "" : "s") << " saved\n";
  return 0;
}

// The headset in the browser: one page serves every episode.
int teleop_browser(app::RunConfig config, const std::string& where, bool as_json, bool status_lines,
                   int episodes, const std::string& token) {
  if (!browser_factory()) return exec_program(Program::kMedia);
  app::prepare_browser_session(config, where);
  std::unique_ptr<BrowserFrontEnd> browser = browser_factory()(
      *config.controller.teleop.browser, token, config.controller.teleop.stop_ms, as_json);
  return run_episodes(std::move(config), where, as_json, status_lines, episodes, &browser->source(),
                      nullptr, browser.get());
}

int teleop(app::RunConfig config, const std::string& where, bool as_json, bool status_lines,
           int episodes) {
  if (config.controller.type != app::ControllerType::kTeleop && !config.controller.shared)
    throw app::ConfigError(where + ": controller.type must be teleop for avaloha teleop (got " +
                           std::string(app::name_of(config.controller.type)) +
                           "; or controller.shared true, or --policy CHECKPOINT)");
  if (episodes > 1 && config.controller.teleop.trace.empty())
    throw app::ConfigError(
        "--episodes: a replay of one episode's input is one episode; give a "
        "config with a trace of several");
  if (const int p = program_for(config); p >= 0) return exec_program(static_cast<Program>(p));
  std::optional<tp::TraceSource> trace;
  if (!config.controller.teleop.trace.empty())
    trace.emplace(app::read_teleop_trace(config.controller.teleop.trace));
  return run_episodes(std::move(config), where, as_json, status_lines, episodes,
                      trace ? &*trace : nullptr, trace ? &*trace : nullptr, nullptr);
}

}  // namespace

void set_browser_factory(BrowserFactory factory) {
  browser_factory() = std::move(factory);
}

void register_teleop(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto inputs = std::make_shared<std::string>();
  auto episode = std::make_shared<std::string>();
  auto js = std::make_shared<bool>(false);
  auto status = std::make_shared<bool>(false);
  auto demo_trace = std::make_shared<std::string>();
  auto task = std::make_shared<std::string>();
  auto seed = std::make_shared<std::uint64_t>(0);
  auto at_zero = std::make_shared<bool>(false);
  auto episodes = std::make_shared<int>(1);
  auto format = std::make_shared<std::string>();
  auto browser = std::make_shared<bool>(false);
  auto listen = std::make_shared<std::string>();
  auto port = std::make_shared<int>(-1);
  auto token = std::make_shared<std::string>();
  auto cert_dir = std::make_shared<std::string>();
  auto codec = std::make_shared<std::string>();
  auto bitrate = std::make_shared<int>(0);
  auto policy = std::make_shared<std::string>();
  auto* t = app.add_subcommand(
      "teleop",
      "teleoperate the robot (sim, hil or dxl) from an input source: a recorded pose trace, "
      "a teleop episode's input stream, or the headset page it serves (--browser); waits for the "
      "start gesture, records, saves "
      "(docs/TELEOP.md)");
  t->add_option("--config", *config,
                "JSON run config with controller.type teleop and controller.teleop (trace or "
                "inputs_from, hands, head, head_clutch, stale_ms, stop_ms, episode_s); see "
                "tools/configs/teleop_sim.json");
  t->add_option("--write-demo-trace", *demo_trace,
                "write a recorded head trace that looks around the table (start, 12 s, stop) to "
                "this file and exit; a teleop config's controller.teleop.trace plays it");
  t->add_option("--task", *task,
                "with --write-demo-trace: record the operator from this task's scripted "
                "demonstrator instead (head and both controllers), and write the run config "
                "that plays it beside the trace (.json)");
  t->add_option("--seed", *seed, "with --task: the task's seed");
  t->add_flag("--at-zero", *at_zero,
              "with --write-demo-trace (no --task): level the head with the AV camera at all "
              "joints 0 (firmware-sim without physics starts there), not at the start pose");
  t->add_option("--episodes", *episodes,
                "episodes in a row, the task reset between them (the seed counts up on sim); "
                "with --write-demo-trace --task: a trace of that many demonstrations")
      ->check(CLI::Range(1, 10000));
  t->add_option("--inputs-from", *inputs,
                "replay the input stream of this teleop episode instead of the config's source "
                "(on sim: the same episode, bit for bit)");
  t->add_option("--episode", *episode,
                "record the episode here (overrides record.episode; with --format lerobot, the "
                "dataset folder each episode is appended to)");
  t->add_option("--format", *format,
                "hdf5 or lerobot: a LeRobot v3.0 dataset written while the episode runs "
                "(overrides record.format)")
      ->check(CLI::IsMember({"hdf5", "lerobot"}));
  t->add_flag("--browser", *browser,
              "take the input from the headset page this serves (HTTPS + WebSocket on one port; "
              "WebXR in the headset's browser, or a desktop browser with mouse and keys); the "
              "eyes go to it over WebRTC (docs/TELEOP.md)");
  t->add_option("--listen", *listen,
                "with --browser: the address to serve on (default 127.0.0.1; 0.0.0.0 for a "
                "headset on the LAN)");
  t->add_option("--port", *port, "with --browser: the port (default 8443; 0: any free one)")
      ->check(CLI::Range(0, 65535));
  t->add_option("--token", *token,
                "with --browser: the session token the URL must carry (default: 128 random "
                "bits; at least 16 characters)");
  t->add_option("--cert-dir", *cert_dir,
                "with --browser: where the self-signed certificate is kept (default "
                "~/.config/avaloha/teleop)");
  t->add_option("--codec", *codec, "with --browser: h264 (default) or vp8")
      ->check(CLI::IsMember({"h264", "vp8"}));
  t->add_option("--bitrate-kbps", *bitrate, "with --browser: the video bitrate (default 4000)")
      ->check(CLI::Range(100, 100000));
  t->add_option("--policy", *policy,
                "shared control: this ACT checkpoint (pretrained_model/) drives and the operator "
                "takes an arm over while holding its grip, hands it back by letting go; the "
                "episode records who commanded each tick (docs/TELEOP.md)");
  t->add_flag("--json", *js, "print the run report as JSON");
  t->add_flag("--status", *status, "print the operator's status as JSON lines as it changes");
  t->callback([=] {
    run_subcommand("teleop", [&] {
      if (!demo_trace->empty())
        return write_demo_trace(*demo_trace, *task, *seed, *episodes, *at_zero);
      if (config->empty())
        throw app::ConfigError("give --config FILE (a run config with controller.type teleop)");
      app::RunConfig c = app::RunConfig::load(*config);
      if (!policy->empty()) {
        // The operator's config, with ACT driving and the operator taking over.
        c.controller.type = app::ControllerType::kAct;
        c.controller.checkpoint = *policy;
        c.controller.shared = true;
        // Ends on B (saved) or Y (discarded), or after ticks (default two minutes).
        const double ms = c.period_ms.value_or(c.backend == app::BackendKind::kDxl ? 20.0 : 40.0);
        if (c.ticks == 0) c.ticks = std::llround(120'000.0 / ms);
        c.validate(*config);
      }
      if (!inputs->empty()) {
        c.controller.teleop.trace.clear();
        c.controller.teleop.inputs_from = *inputs;
      }
      if (!episode->empty()) c.record.episode = *episode;
      if (!format->empty()) {
        c.record.format = *app::parse_name<app::RecordFormat>(*format);
        if (c.record.episode.empty())
          throw app::ConfigError("--format " + *format +
                                 ": give --episode (where to record) or record.episode");
      }
      if (*browser) {
        app::BrowserConfig b = c.controller.teleop.browser.value_or(app::BrowserConfig{});
        if (!listen->empty()) b.listen = *listen;
        if (*port >= 0) b.port = *port;
        if (!cert_dir->empty()) b.cert_dir = *cert_dir;
        if (!codec->empty()) b.codec = *codec;
        if (*bitrate > 0) b.bitrate_kbps = *bitrate;
        c.controller.teleop.browser = b;
        if (c.controller.type != app::ControllerType::kTeleop && !c.controller.shared)
          throw app::ConfigError(*config +
                                 ": controller.type must be teleop for avaloha teleop (or "
                                 "shared: true, or --policy)");
        return teleop_browser(std::move(c), *config, *js, *status, *episodes, *token);
      }
      for (const bool given : {!listen->empty(), *port >= 0, !token->empty(), !cert_dir->empty(),
                               !codec->empty(), *bitrate > 0})
        if (given)
          throw app::ConfigError(
              "--listen, --port, --token, --cert-dir, --codec and --bitrate-kbps go with "
              "--browser");
      return teleop(std::move(c), *config, *js, *status, *episodes);
    });
  });
}

}  // namespace avaloha::cli
