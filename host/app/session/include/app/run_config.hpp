// A run of the host loop as data (backend, task, controller, cameras, recording, limits), read
// from JSON and validated in one place: every error names the key and what it may be.
#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "app/config_error.hpp"
#include "host/realtime.hpp"
#include "host/teleop_modes.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::app {

// The choices a run config names, as types: read from their names once, when the config is read.
enum class BackendKind : std::uint8_t { kSim, kHil, kDxl };
enum class ControllerType : std::uint8_t {
  kHold,
  kReplay,
  kLookAt,
  kScripted,
  kWave,
  kTeleop,
  kAct,
};
enum class OnRecordError : std::uint8_t { kStop, kContinue };
// How an episode is recorded: our HDF5 episode file, or an episode appended to a LeRobot v3.0
// dataset folder as it runs (docs/DATASETS.md).
enum class RecordFormat : std::uint8_t { kHdf5, kLeRobot };
enum class GlChoice : std::uint8_t { kAuto, kEgl, kOsmesa };  // sim's renderer (sim::GlBackend)

// Each choice's name in JSON, and the value of a name (nullopt: none).
template <class E>
struct EnumName {
  E value;
  std::string_view name;
};
std::span<const EnumName<BackendKind>> enum_names(BackendKind) noexcept;
std::span<const EnumName<ControllerType>> enum_names(ControllerType) noexcept;
std::span<const EnumName<OnRecordError>> enum_names(OnRecordError) noexcept;
std::span<const EnumName<RecordFormat>> enum_names(RecordFormat) noexcept;
std::span<const EnumName<GlChoice>> enum_names(GlChoice) noexcept;
std::span<const EnumName<host::teleop::Hands>> enum_names(host::teleop::Hands) noexcept;
std::span<const EnumName<host::teleop::HeadClutch>> enum_names(host::teleop::HeadClutch) noexcept;
std::span<const EnumName<host::RealtimeMode>> enum_names(host::RealtimeMode) noexcept;

template <class E>
std::string_view name_of(E value) noexcept {
  for (const auto& n : enum_names(E{}))
    if (n.value == value) return n.name;
  return "?";
}
template <class E>
std::optional<E> parse_name(std::string_view name) noexcept {
  for (const auto& n : enum_names(E{}))
    if (n.name == name) return n.value;
  return std::nullopt;
}
// "sim, hil or dxl": every name, for messages and --help.
template <class E>
std::string name_list() {
  std::string s;
  const auto all = enum_names(E{});
  for (std::size_t i = 0; i < all.size(); ++i)
    s += (i == 0 ? "" : i + 1 == all.size() ? " or " : ", ") + std::string(all[i].name);
  return s;
}

struct UvcDeviceConfig {
  std::string name, device;
  int width = 640, height = 480;
  double fps = 30.0;
  bool stereo = false;  // the ZED Mini: one side-by-side frame, two cameras
};

struct CameraConfig {
  bool render = false;  // sim: render the six cameras
  int width = 320, height = 240;
  GlChoice gl = GlChoice::kAuto;         // sim
  std::vector<UvcDeviceConfig> devices;  // hil, dxl
};

struct DxlArmConfig {
  std::string name, port;
  std::string bus;          // default: the robot description's bus of the arm, else its name
  std::string calibration;  // file; empty: the bus's default calibration
  bool commanded = true;
};

struct FirmwareSimConfig {
  std::string executable;  // empty: the one beside avaloha
  std::vector<std::string> faults;
  int lockstep_timeout_ms = 2000;
  bool wire_timing = false;
  // true: a MuJoCo world moves the servos, stepping in lockstep with the loop (virtual time);
  // false: the servos alone, moving in real time (the loop on CLOCK_MONOTONIC, like hardware).
  bool physics = true;
};

// The headset page (docs/TELEOP.md, `avaloha teleop --browser`): where it is served and how the
// eyes are encoded.
struct BrowserConfig {
  std::string listen = "127.0.0.1";  // loopback unless told: a LAN headset needs 0.0.0.0 or an IP
  int port = 8443;
  std::string codec = "h264";  // h264 | vp8 (the page's choice wins when it decodes only one)
  int bitrate_kbps = 4000;
  // A test pattern as the two eyes at this size and rate instead of the cameras (benchmarks, and
  // backends without eye cameras); 0: the eye cameras (protocol::eye_camera).
  int synthetic_width = 0, synthetic_height = 0;
  int fps = 30;
  std::string cert_dir;  // empty: ~/.config/avaloha/teleop
};

struct TeleopConfig {
  std::string trace;        // CSV: arrive_ms, then the message's 30 columns (host/teleop.hpp)
  std::string inputs_from;  // a teleop episode: its /teleop/messages
  host::teleop::Hands hands = host::teleop::Hands::kControllers;
  bool head = true;  // the headset drives the AV arm
  host::teleop::HeadClutch head_clutch = host::teleop::HeadClutch::kAlways;
  double stale_ms = 200, stop_ms = 1500;
  // After a gap in the input, the camera goes back to the head at most this fast.
  double head_catchup_rad_s = 0.5, head_catchup_m_s = 0.1;
  double episode_s = 0;  // > 0: an episode ends (saved) after this long
  std::optional<BrowserConfig> browser;
};

// DAgger in simulation (app/dagger.hpp): when the task's demonstrator takes over from the
// driving controller.
struct DaggerConfig {
  double stall_s = 6.0;  // no stage progress this long
  double lost_s = 0.5;   // a stage reached, then lost this long
};

struct ControllerConfig {
  ControllerType type = ControllerType::kHold;
  std::string actions;                    // replay: CSV of joint targets, one row per tick
  std::vector<std::vector<double>> rows;  // replay, in memory (a front end's; not in JSON)
  // look_at
  std::string arm = std::string(protocol::active_vision_arm().name);
  std::vector<std::array<double, 3>> points;
  int ticks_per_point = 25;
  double distance = 0.3;
  // scripted: the demonstrator of the task (sim backend only)
  double tail_s = 1.0;  // held after the last waypoint, so the stage settles
  // act
  std::string checkpoint;
  std::optional<double> wait_ms;
  int n_action_steps = 0;
  std::optional<double> temporal_ensemble;
  // wave: amplitude (rad) and frequency (Hz) of a sine about each joint's middle
  double amplitude = 0.3, frequency_hz = 0.5;
  // teleop (docs/TELEOP.md): the operator's input from a recorded trace (CSV), or the input
  // stream of a recorded teleop episode (replayed bit for bit on sim); who drives the hands
  TeleopConfig teleop;
  // Shared control (any type but teleop): this controller drives, and the operator of `teleop`
  // takes over an arm while holding its grip and hands it back by letting go; the episode
  // records who commanded each arm and what this controller proposed (docs/TELEOP.md).
  bool shared = false;
  // DAgger (sim only, any type but teleop): this controller drives and the task's demonstrator
  // takes over on the rule, hands back once the stage is recovered; recorded as shared is.
  std::optional<DaggerConfig> dagger;
};

// The IK stage's tuning (host::KinSolver); the defaults are the solver's own.
struct IkConfig {
  double position_integral = 0.0;
  bool manipulator_dls = false;
  double forearm_roll_limit = 0.0;  // > 0: the manipulators' forearm roll narrowed to +-this
  // The AV arm's DLS gain (position and orientation), its step the control period; default the
  // paper's simulation 0.9 (its real robot: 0.3, tools/configs/teleop_hardware.json).
  std::optional<double> av_gain;
};

struct RecordConfig {
  RecordFormat format = RecordFormat::kHdf5;
  // hdf5: the episode file (empty: no episode; "{n}" picks the next free index); lerobot: the
  // dataset folder the episode is appended to (made when it is not there).
  std::string episode;
  // lerobot: the videos' codec (h264 keeps up with six 480x640 cameras at 50 fps on two cores;
  // av1, LeRobot's default, is a third as fast) and the task text (default: the task's name).
  std::string codec = "h264";
  std::string task_text;
  // false: an episode that ends below the task's last stage (simulation) is not kept.
  bool keep_failed = true;
  int compression = 1;
  int queue_ticks = 16;
  bool all_qpos = false;  // sim: also the whole simulation state (for the 2-arm re-render)
  // When recording stops (the disk filled): "stop" ends the run there, "continue" runs on
  // unrecorded. Either way what was recorded stays a readable episode.
  OnRecordError on_error = OnRecordError::kStop;
  // Crash-safe writing (SWMR, a flush point every flush_s): a killed run leaves a file that
  // `avaloha recover` turns into an episode holding every tick up to 1 s before the kill.
  bool durable = true;
  double flush_s = 0.25;
};

struct TelemetryConfig {
  std::string url = "udpm://239.255.76.67:7667?ttl=0";
  std::string prefix = "AVALOHA_";
  std::string log;
};

struct RunConfig {
  BackendKind backend = BackendKind::kSim;
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  bool two_arm = false;             // sim: the 2-arm scene (no AV arm: 14 joints, 4 cameras)
  std::int64_t ticks = 0;           // 0: until the controller finishes
  std::optional<double> period_ms;  // default: the simulation's 40 (sim, hil), 20 (dxl)
  ControllerConfig controller;
  CameraConfig cameras;
  IkConfig ik;
  std::optional<double> max_step_rad;
  // The safety envelope's velocities and accelerations scaled by this (0.01..1): a slower run,
  // never a faster one.
  double speed_scale = 1.0;
  std::optional<int> max_stale_ticks, watchdog_ticks;
  // Arms on ports of their own exchange their buses at the same time (host::LoopConfig); false:
  // one after another, the old way, kept to compare against.
  bool parallel_buses = true;
  RecordConfig record;
  std::optional<TelemetryConfig> telemetry;
  host::RealtimeConfig realtime;
  std::vector<DxlArmConfig> arms;  // dxl
  FirmwareSimConfig firmware_sim;  // hil
  std::optional<double> bus_margin_ms;
  // The servos' Bus Watchdog on commanded arms (hil, dxl): the arm stops this long after the
  // host's last instruction. Default 200 ms; 0 turns it off; never armed in lockstep.
  std::optional<int> bus_watchdog_ms;
  std::string out = "out/run";  // empty: write nothing but the episode
  // sim: hold every tick to the wall clock (a person in the loop sees real time). A front end's
  // setting (the browser teleop), not in JSON: every file-driven sim run stays lockstep.
  bool wall_paced = false;
  // sim: the folder of the MJCF files (empty: the built-in ones). A front end's setting (`sim
  // render --model-dir`), not in JSON.
  std::string model_dir;

  // `where` names the source in errors ("run.json"). Throws ConfigError naming the key.
  static RunConfig from_json(const nlohmann::json& j, const std::string& where);
  // Reads and parses a file; throws ConfigError naming the file.
  static RunConfig load(const std::string& path);
  nlohmann::json to_json() const;
  // The checks that need no file or device; from_json runs them, and so does a session.
  void validate(const std::string& where) const;
};

// A CSV of numbers, one row per line ('#' lines and blank lines skipped), e.g. joint targets per
// tick; width > 0 requires that many values a row. Throws ConfigError naming path:line. NaN and
// inf are refused unless `non_finite` (a teleop trace keeps what a source sent, to replay it).
std::vector<std::vector<double>> read_number_rows(const std::string& path, std::size_t width = 0,
                                                  bool non_finite = false);

}  // namespace avaloha::app
