// The composition root: a run config becomes a backend (the only place besides tests that names
// one), a controller, the loop and its sinks; a session runs them and returns what happened.
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "app/fwsim_process.hpp"
#include "app/run_config.hpp"
#include "hal/robot.hpp"
#include "host/loop.hpp"

namespace avaloha::hal {
class DxlArm;
}  // namespace avaloha::hal
namespace avaloha::sim {
class SimRobot;
}
namespace avaloha::host {
class LcmTelemetry;
}  // namespace avaloha::host
namespace avaloha::host::teleop {
class TeleopController;
class Source;
}  // namespace avaloha::host::teleop

namespace avaloha::app {

// What the loop runs on; owns whichever backend the config chose.
struct Backend {
  std::string kind;  // sim, hil, dxl
  std::unique_ptr<sim::SimRobot> sim;
  std::optional<FirmwareSimProcess> fwsim;
  std::vector<std::unique_ptr<hal::DxlArm>> dxl_arms;
  std::vector<std::shared_ptr<void>> devices;  // camera devices, kept open for `cameras`
  std::unique_ptr<hal::Clock> own_clock;
  std::vector<hal::Arm*> arms;
  std::vector<hal::Camera*> cameras;
  hal::Clock* clock = nullptr;
  double period_s = 0.04;
  std::string link_dir;  // hil: firmware-sim's links, removed with the backend

  Backend();
  Backend(Backend&&) noexcept;
  Backend& operator=(Backend&&) noexcept;
  ~Backend();
  // The task's stage now, when the backend knows it (-1 otherwise). Not for the tick on hil.
  int stage();
  // "left_waist", ...: the same names on every backend (protocol/robot_description.hpp).
  std::vector<std::string> joint_names() const;

 private:
  void release() noexcept;
};

// Builds the backend of a config: starts firmware-sim, opens ports and cameras. Throws
// ConfigError naming the key (a bad file, a camera that does not open, firmware-sim missing).
Backend make_backend(const RunConfig& config, const std::string& where);

// Opens a config's camera device and adds its cameras to the backend; registered by the programs
// that link a camera backend (UVC over OpenCV: app/uvc_cameras.hpp), so the others load no video
// library. Throws ConfigError.
using CameraOpener =
    std::function<void(const UvcDeviceConfig&, Backend&, const std::string& where)>;
void register_camera_opener(CameraOpener opener);
bool has_camera_opener();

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

// A controller type that lives outside this library (ACT: libtorch stays out of the processes
// that do not need it). The factory may keep what the controller needs alive in `keep`.
struct ControllerContext {
  const ControllerConfig& config;
  const Backend& backend;
  const host::LoopConfig& loop;
  const std::string& where;
};
using ControllerFactory = std::function<std::unique_ptr<host::Controller>(
    const ControllerContext&, std::vector<std::shared_ptr<void>>& keep)>;
void register_controller(const std::string& type, ControllerFactory factory);
bool has_controller(const std::string& type);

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
  RunConfig config_;
  std::string where_;
  SessionHooks* hooks_;
  std::unique_ptr<Parts> parts_;
};

}  // namespace avaloha::app
