// The composition root: a run config becomes a backend (app/backend.hpp), a controller from the
// registry (app/controller_registry.hpp), the IK stage, the loop and its sinks; a session runs
// them and returns what happened. Front ends (collect, teleop, eval, replay, bench) make sessions
// and run them; a session knows none of them.
#pragma once

#include <atomic>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/backend.hpp"
#include "app/controller_registry.hpp"
#include "app/run_config.hpp"
#include "host/loop.hpp"

namespace avaloha::host {
class LcmTelemetry;
}  // namespace avaloha::host

namespace avaloha::app {

// How a front end looks into a run (the latency bench): wrap the arms and cameras in decorators
// before the loop starts, add a sink, add to the report after.
class SessionHooks {
 public:
  virtual ~SessionHooks() = default;
  virtual void wrap(Backend& backend) = 0;  // may replace backend.arms / .cameras entries
  virtual host::TickSink* sink() = 0;
  virtual void report(const host::Loop& loop, const std::string& controller,
                      nlohmann::json& report) = 0;
  // The loop has stopped and the telemetry is still open (Session::telemetry()): a front end's
  // last messages beside the loop's (the headset's last, partial second of latencies).
  virtual void stopping() {}
};

// What a run did. `json` is the report `avaloha run` prints and writes to timing.json.
struct RunReport {
  host::StopReason stop = host::StopReason::kStartFailed;
  bool ok = false;  // ran to its end, or stopped on request, and the episode (if any) was saved
  std::string why;
  std::int64_t ticks = 0;
  int stage = -1, max_stage = -1;  // stage at the end (-1: the backend does not know)
  std::vector<int> stages;         // per tick, where the backend knows it in the tick (sim)
  std::string episode_path, episode_error, black_box, trajectory, timing_file;
  std::vector<std::string> file_errors;  // report files that could not be written whole
  std::int64_t recorded_ticks = 0;
  double wall_s = 0, episode_write_s = 0;
  double episode_save_s = 0;  // the episode's end to saved (finish(): drain, close, rename)
  nlohmann::json json;
};

class Session {
 public:
  // Builds the backend, the controller, the IK stage and the sinks; throws ConfigError. A front
  // end that builds its own controller (eval reuses one loaded policy) passes `controller`; it
  // is then used whatever config.controller.type says.
  // A teleop session takes its messages from `teleop_source` where one is given (a front end's
  // source that outlives the session: a trace of several episodes, the browser), else from the
  // config's trace or inputs_from.
  Session(const RunConfig& config, std::string where, SessionHooks* hooks = nullptr,
          ControllerFactory controller = {}, host::teleop::Source* teleop_source = nullptr);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  // Runs until the ticks are done, the controller finishes, `stop` is set, or a fault; then saves
  // (episode, trajectory, timing, black box on an error stop) and deactivates every arm.
  RunReport run(const std::atomic<bool>* stop = nullptr);

  const RunConfig& config() const noexcept { return config_; }
  Backend& backend() noexcept;
  const host::Loop& loop() const noexcept;
  // The teleop controller of a teleop session (nullptr otherwise): its status for a front end.
  host::teleop::TeleopController* teleop() noexcept;
  // The session's LCM telemetry (nullptr without a `telemetry` section): where a front end
  // publishes its own messages beside the loop's (LcmTelemetry::publish_beside).
  host::LcmTelemetry* telemetry() noexcept;
  // The task's stage at the last tick, from any thread (-1: the backend does not know it per
  // tick, hil and dxl): what a front end shows beside the teleop status.
  int latest_stage() const noexcept;

 private:
  struct Parts;
  void assemble_loop();
  void finish_episode(RunReport& r);
  void write_files(RunReport& r);
  nlohmann::json report_json(const RunReport& r, const nlohmann::json& realtime);
  RunConfig config_;
  std::string where_;
  SessionHooks* hooks_;
  std::unique_ptr<Parts> parts_;
};

}  // namespace avaloha::app
