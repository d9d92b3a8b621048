// The guided bring-up of an arm on its bus (the 7-DoF AV arm by default) as a library: steps that
// read everything, plan their register changes, ask the operator, write and read back; the
// operator is an interface, so the terminal (`avaloha bringup`) or a web page can drive them.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace avaloha::app {

// The person at the bench, as the procedure talks to them.
class Operator {
 public:
  virtual ~Operator() = default;
  virtual void say(const std::string& line) = 0;
  // A plan of changes (or a motion) to approve: true = go ahead; false = no, or no answer.
  virtual bool confirm(const std::string& question) = 0;
  // Something to do by hand (hold the arm, move a joint); returns when they say they are ready.
  virtual void wait(const std::string& what) = 0;
  // Whether there is someone to ask (false: every change needs --yes).
  virtual bool interactive() const = 0;
  // Ctrl-C or the page's stop: honoured between two writes, never inside one.
  virtual bool stop_requested() const = 0;
};

// A fault or a state the procedure cannot work from; nothing further is written (exit 1).
struct BringupFault : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// A change was shown and not approved (non-interactive without --yes, a "no", --dry-run; exit 3).
struct BringupNotApproved : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct BringupBus {
  std::string port;
  std::uint32_t baud = 1000000;
  double margin_ms = 20.0;  // bring-up is not latency-bound; a busy host should not fail it
  double latency_ms = 1.0;
  double return_delay_us = 0.0;
};

struct BringupOptions {
  BringupBus bus;
  bool quiet = false;  // say nothing (the front end prints the summary as JSON)
  std::string layout = "av7";
  std::string out = "out/bringup";
  std::string steps = "all";
  std::vector<std::uint8_t> ids;     // to scan (discover)
  std::vector<std::uint32_t> bauds;  // to scan, in this order
  std::vector<std::string> assign;   // "OLD_ID@BAUD=NEW_ID"
  bool yes = false, dry_run = false, non_interactive = false;
  double max_offset_deg = 20.0;
  double hand_timeout_s = -1.0;  // -1: 60 s interactive, 0 non-interactive (look once)
  double hand_threshold_deg = 10.0;
  std::string sweep_joints;  // default: the wrist joints of the layout
  double sweep_speed_deg_s = 15.0;
  double sweep_range_deg = 180.0;  // at most this far either side of the zero
  double spike_ma = 900.0;
  double margin_deg = 5.0;
  double max_temperature_c = 70.0;
  double sweep_rate_hz = 50.0;
  double shadow_tolerance_ticks = 20.0;
  std::string camera;  // /dev/videoN or a recorded side-by-side file; "" or none: skipped
  double camera_seconds = 2.0;
};

struct BringupResult {
  int exit_code = 0;       // 0 done, 1 a fault, 3 a change not approved
  std::string stopped_at;  // the step, when it stopped
  std::string why;
  nlohmann::json summary;  // OUT/bringup.json's state
};

// "all" or "discover,configure,..." -> the steps in order; throws ConfigError naming a bad one.
std::vector<std::string> bringup_steps(const std::string& spec);
// Runs the steps; bad options or state files throw ConfigError (exit 2 for the front end).
BringupResult run_bringup(const BringupOptions& options, Operator& op);

}  // namespace avaloha::app
