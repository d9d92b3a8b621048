// `avaloha bringup`: the guided bring-up of an arm (app/bringup.hpp) with the operator at this
// terminal: changes are asked [y/N] on stdin, hand work waits for Enter, Ctrl-C stops between
// two writes.
#include <unistd.h>

#include <iostream>

#include "app/bringup.hpp"
#include "common.hpp"

namespace avaloha::cli {
namespace {

struct CliOptions {
  BusOptions bus;
  std::string ids = "0-20";
  std::string bauds = "1000000,57600,115200,2000000,3000000,4000000";
  app::BringupOptions bringup;
};

class TerminalOperator final : public app::Operator {
 public:
  explicit TerminalOperator(const StopOnSignal& stop) : stop_(stop) {}
  void say(const std::string& line) override { std::cout << line << "\n" << std::flush; }
  bool confirm(const std::string& question) override {
    std::cout << question << " [y/N] " << std::flush;
    std::string answer;
    if (!std::getline(std::cin, answer)) return false;
    return answer == "y" || answer == "Y" || answer == "yes";
  }
  void wait(const std::string& what) override {
    std::cout << what << " Press Enter when ready. " << std::flush;
    std::string line;
    std::getline(std::cin, line);
  }
  bool interactive() const override { return ::isatty(STDIN_FILENO) != 0; }
  bool stop_requested() const override { return stop_.requested(); }

 private:
  const StopOnSignal& stop_;
};

int bringup(const CliOptions& c) {
  app::BringupOptions o = c.bringup;
  o.bus = {c.bus.port, c.bus.baud, c.bus.margin_ms, c.bus.latency_ms, c.bus.return_delay_us};
  o.quiet = c.bus.json;
  o.ids = parse_ids(c.ids);
  o.bauds = parse_bauds(c.bauds);
  StopOnSignal stop;
  TerminalOperator op(stop);
  const app::BringupResult r = app::run_bringup(o, op);
  if (r.exit_code != 0)
    std::cerr << "avaloha bringup: stopped at step " << r.stopped_at << ": " << r.why << "\n";
  if (c.bus.json) print_json(r.summary);
  return r.exit_code;
}

}  // namespace

void register_bringup(CLI::App& app) {
  auto o = std::make_shared<CliOptions>();
  auto* c = app.add_subcommand("bringup", summary("bringup"));
  o->bus.margin_ms = 20.0;  // bring-up is not latency-bound; a busy host should not fail it
  add_bus_options(*c, o->bus);
  auto& b = o->bringup;
  c->add_option("--layout", b.layout, "av7 (default), vx300s or wx250s");
  c->add_option("--out", b.out, "folder for calibration.json, bringup.json, report.md, plots")
      ->capture_default_str();
  c->add_option("--steps", b.steps,
                "comma-separated: discover, configure, zero, directions, sweep, camera, write; or "
                "all")
      ->capture_default_str();
  c->add_option("--ids", o->ids, "IDs to scan")->capture_default_str();
  c->add_option("--bauds", o->bauds, "baud rates to scan")->capture_default_str();
  c->add_option("--assign", b.assign, "OLD_ID@BAUD=NEW_ID when a found servo fits two places");
  c->add_flag("--yes", b.yes, "approve every change and motion (scripts, tests)");
  c->add_flag("--dry-run", b.dry_run, "show what each step would change; write nothing");
  c->add_flag("--non-interactive", b.non_interactive,
              "never ask (stdin that is not a terminal implies it); without --yes a change stops "
              "the run with exit 3");
  c->add_option("--max-offset-deg", b.max_offset_deg,
                "zero: refuse a joint further than this from its nominal zero")
      ->capture_default_str();
  c->add_option("--hand-timeout-s", b.hand_timeout_s,
                "directions: how long to wait for each joint to be moved (default 60 s, 0 when "
                "non-interactive)");
  c->add_option("--hand-threshold-deg", b.hand_threshold_deg, "directions: a move counts past this")
      ->capture_default_str();
  c->add_option("--sweep-joints", b.sweep_joints, "comma-separated (default: the wrist joints)");
  c->add_option("--sweep-speed-deg-s", b.sweep_speed_deg_s)->capture_default_str();
  c->add_option("--sweep-range-deg", b.sweep_range_deg,
                "sweep at most this far either side of the zero")
      ->capture_default_str();
  c->add_option("--spike-ma", b.spike_ma, "sweep: stop at a current above this")
      ->capture_default_str();
  c->add_option("--margin-deg", b.margin_deg, "sweep: new limit this far inside the spike")
      ->capture_default_str();
  c->add_option("--max-temperature-c", b.max_temperature_c)->capture_default_str();
  c->add_option("--sweep-rate-hz", b.sweep_rate_hz)->capture_default_str();
  c->add_option("--camera", b.camera,
                "camera: /dev/videoN of the ZED Mini, or a recorded side-by-side video");
  c->add_option("--camera-seconds", b.camera_seconds)->capture_default_str();
  c->callback([o] { run_subcommand("bringup", [&] { return bringup(*o); }); });
}

}  // namespace avaloha::cli
