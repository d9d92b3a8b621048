// Sessions: the backend, controller, IK stage and sinks of a run config, the loop over them, and
// what it leaves behind (episode, trajectory, timing report, black box).
#include "app/session.hpp"

#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <utility>

#include "app/scripted.hpp"
#include "app/teleop.hpp"
#include "app/timing_report.hpp"
#include "hal/dxl_arm.hpp"
#include "host/controllers.hpp"
#include "host/episode_recorder.hpp"
#include "host/kin_solver.hpp"
#include "host/lcm_telemetry.hpp"
#include "host/realtime.hpp"
#include "host/teleop.hpp"
#include "protocol/robot_description.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

Backend::Backend() = default;
Backend::Backend(Backend&& o) noexcept {
  *this = std::move(o);
}
Backend& Backend::operator=(Backend&& o) noexcept {
  if (this == &o) return *this;
  release();
  kind = std::move(o.kind);
  sim = std::move(o.sim);
  if (o.fwsim) fwsim.emplace(std::move(*o.fwsim));
  o.fwsim.reset();
  dxl_arms = std::move(o.dxl_arms);
  devices = std::move(o.devices);
  own_clock = std::move(o.own_clock);
  arms = std::move(o.arms);
  cameras = std::move(o.cameras);
  clock = o.clock;
  period_s = o.period_s;
  link_dir = std::exchange(o.link_dir, std::string());
  return *this;
}
Backend::~Backend() {
  release();
}
void Backend::release() noexcept {
  // The arms close their ports before firmware-sim goes; then its links folder.
  arms.clear();
  cameras.clear();
  devices.clear();
  dxl_arms.clear();
  if (fwsim) fwsim->stop();
  fwsim.reset();
  if (!link_dir.empty()) {
    std::error_code ec;
    fs::remove_all(link_dir, ec);
    link_dir.clear();
  }
}

int Backend::stage() {
  if (sim) return sim->world().stage();
  if (fwsim) {
    try {
      const auto st = json::parse(fwsim->command("status"));
      if (st.contains("physics")) return st["physics"].value("stage", -1);
    } catch (const std::exception&) {
    }
  }
  return -1;
}

std::vector<std::string> Backend::joint_names() const {
  std::vector<std::string> names;
  for (hal::Arm* a : arms)
    for (int j = 0; j < a->joint_count(); ++j)
      names.push_back(protocol::qualified_joint(a->name(), a->joint_name(j)));
  return names;
}

namespace {

// The arm a port, a calibration and the config say must be one arm: a calibration made for
// another arm or layout (the AV arm's on a manipulator drives its gripper as a wrist), or the udev
// link of another bus, is refused before anything is opened. (Identical layouts look alike on
// the bus: puppet_left and puppet_right are told apart only by their links.)
void check_identity(const hal::DxlArmConfig& c, const std::string& bus_name,
                    const std::string& calibration_file, const std::string& where) {
  const auto link = std::filesystem::path(c.bus.path).filename().string();
  if (link.rfind("ttyDXL_", 0) == 0 && link.substr(7) != bus_name &&
      protocol::find_arm(link.substr(7)) != nullptr)
    throw ConfigError(where + ": port " + c.bus.path + " is the bus of " + link.substr(7) +
                      ", not " + bus_name + " (arm " + c.name +
                      "); give this arm's port, or the \"bus\" it is on");
  const auto* described = protocol::find_arm(bus_name);
  const std::string file = calibration_file.empty() ? "the default calibration" : calibration_file;
  if (!c.calibration.arm.empty() && c.calibration.arm != bus_name)
    throw ConfigError(where + ": " + file + " is the calibration of " + c.calibration.arm +
                      ", not of " + bus_name + " (arm " + c.name + "); give this arm's file");
  if (described && c.calibration.layout != described->layout)
    throw ConfigError(where + ": " + file + " is for the " + c.calibration.layout + " layout; " +
                      bus_name + " (arm " + c.name + ") is " + std::string(described->layout) +
                      "; give this arm's calibration");
}

hal::DxlArmConfig dxl_config(const std::string& name, const std::string& bus_name,
                             const std::string& port, const std::string& calibration_file,
                             double margin_ms, const std::string& where) {
  hal::DxlArmConfig c;
  c.name = name;
  c.bus.path = port;
  c.bus.timing.margin = std::chrono::microseconds(static_cast<long>(margin_ms * 1000));
  if (!calibration_file.empty()) {
    try {
      c.calibration = hal::load_calibration(calibration_file);
    } catch (const std::runtime_error& e) {
      throw ConfigError(where + ": " + e.what());
    }
  } else {
    auto d = hal::default_calibration(bus_name);
    if (!d)
      throw ConfigError(where + ": arm '" + name +
                        "' needs a \"calibration\" file (no default for bus '" + bus_name +
                        "'; defaults: puppet_left, puppet_right, puppet_middle, master_left, "
                        "master_right)");
    c.calibration = *d;
  }
  check_identity(c, bus_name, calibration_file, where);
  return c;
}

// A private folder for firmware-sim's links (mkdtemp: never a predictable or existing name).
std::string private_link_dir(const std::string& where) {
  std::string tmpl = (fs::temp_directory_path() / "avaloha_hil_XXXXXX").string();
  if (!::mkdtemp(tmpl.data()))
    throw ConfigError(where + ": cannot make a folder for firmware-sim's links in " +
                      fs::temp_directory_path().string());
  return tmpl;
}

}  // namespace

namespace {
CameraOpener& camera_opener() {
  static CameraOpener opener;
  return opener;
}
}  // namespace

void register_camera_opener(CameraOpener opener) {
  camera_opener() = std::move(opener);
}
bool has_camera_opener() {
  return static_cast<bool>(camera_opener());
}

namespace {
bool needs_leaders(const RunConfig& cfg) {
  return cfg.controller.type == "teleop" && cfg.controller.teleop.hands == "leaders";
}
bool is_leader(std::string_view arm) {
  const auto* d = protocol::find_arm(arm);
  return d && d->role == protocol::ArmRole::kLeader;
}
}  // namespace

namespace {
// The simulation's clock held to the wall clock: a tick steps the world as in lockstep, then
// waits (absolute deadline) until as much wall time has passed as simulated time. The steps are
// the same as lockstep's; only the person watching sees real time.
class WallPacedClock final : public hal::Clock {
 public:
  explicit WallPacedClock(hal::Clock& sim) : sim_(sim) {}
  std::int64_t now_ns() const noexcept override { return sim_.now_ns(); }
  hal::WaitResult sleep_until(std::int64_t deadline_ns) noexcept override {
    const hal::WaitResult r = sim_.sleep_until(deadline_ns);
    if (r == hal::WaitResult::kFailed) return r;
    if (start_ns_ < 0) start_ns_ = wall_.now_ns() - deadline_ns;
    // Behind the wall clock (a slow render): no wait, and not "late" either, which would make
    // the loop skip a tick: the steps stay lockstep's, only real time is not kept then.
    wall_.sleep_until(start_ns_ + deadline_ns);
    return r;
  }
  bool simulated() const noexcept override { return true; }

 private:
  hal::Clock& sim_;
  hal::MonotonicClock wall_;
  std::int64_t start_ns_ = -1;
};
}  // namespace

Backend make_backend(const RunConfig& cfg, const std::string& where) {
  Backend b;
  b.kind = cfg.backend;
  if (b.kind == "sim") {
    sim::SimRobotOptions so;
    so.task = cfg.task;
    so.seed = cfg.seed;
    so.render = cfg.cameras.render;
    so.width = cfg.cameras.width;
    so.height = cfg.cameras.height;
    so.world.av_arm = !cfg.two_arm;
    so.gl = sim::parse_gl_backend(cfg.cameras.gl);
    b.sim = std::make_unique<sim::SimRobot>(so);
    b.arms.assign(b.sim->arms().begin(), b.sim->arms().end());
    b.cameras.assign(b.sim->cameras().begin(), b.sim->cameras().end());
    b.clock = &b.sim->clock();
    if (cfg.wall_paced) {
      b.own_clock = std::make_unique<WallPacedClock>(*b.clock);
      b.clock = b.own_clock.get();
    }
    b.period_s = b.sim->control_period();
    return b;
  }
  for (std::size_t i = 0; i < cfg.cameras.devices.size(); ++i) {
    if (!camera_opener())
      throw ConfigError(where + ": cameras.devices: this program has no camera backend");
    camera_opener()(cfg.cameras.devices[i], b,
                    where + " cameras.devices[" + std::to_string(i) + "]");
  }
  const bool lockstep = b.kind == "hil" && cfg.firmware_sim.physics;
  const double margin_ms = cfg.bus_margin_ms.value_or(lockstep          ? 200.0
                                                      : b.kind == "hil" ? 20.0
                                                                        : 2.0);
  if (b.kind == "hil") {
    // Teleop from leader arms: firmware-sim plays them too (moved by its `hand` / `play`).
    std::vector<protocol::ArmDescription> buses(protocol::simulated_arms().begin(),
                                                protocol::simulated_arms().end());
    if (needs_leaders(cfg))
      for (const auto& arm : protocol::arms())
        if (arm.role == protocol::ArmRole::kLeader) buses.push_back(arm);
    std::vector<std::string> args;
    for (const auto& arm : buses) {
      args.push_back("--bus");
      args.push_back(std::string(arm.bus) + "=" + std::string(arm.layout));
    }
    if (lockstep)
      for (const std::string& a : {std::string("--physics"), cfg.task,
                                   std::string("--physics-seed"), std::to_string(cfg.seed)})
        args.push_back(a);
    // Arms connect through stable links (as udev's on the robot): a vanished pty's number can be
    // handed to another program, and a reconnect by number would take that one.
    b.link_dir = private_link_dir(where);
    args.push_back("--link-dir");
    args.push_back(b.link_dir);
    args.push_back("--lockstep-timeout-ms");
    args.push_back(std::to_string(cfg.firmware_sim.lockstep_timeout_ms));
    // Replies held for their wire time at 1 Mbps, so bus round trips look like the robot's.
    if (cfg.firmware_sim.wire_timing) args.push_back("--wire-timing");
    for (const auto& f : cfg.firmware_sim.faults) {
      args.push_back("--fault");
      args.push_back(f);
    }
    auto p = FirmwareSimProcess::start(cfg.firmware_sim.executable.empty()
                                           ? FirmwareSimProcess::default_executable()
                                           : cfg.firmware_sim.executable,
                                       args);
    if (!p) throw ConfigError(where + ": " + p.error());
    b.fwsim.emplace(std::move(p.value()));
    for (const auto& arm : buses) {
      const std::string bus(arm.bus);
      auto c = dxl_config(std::string(arm.name), bus, b.link_dir + "/ttyDXL_" + bus, "", margin_ms,
                          where);
      c.commanded = arm.role != protocol::ArmRole::kLeader;  // leaders: read only, torque off
      // In lockstep the servos' time is not the simulation's: a slow render would trip it.
      c.bus_watchdog_ms = lockstep ? 0 : cfg.bus_watchdog_ms.value_or(c.bus_watchdog_ms);
      b.dxl_arms.push_back(std::make_unique<hal::DxlArm>(std::move(c)));
    }
    if (lockstep)
      b.own_clock = std::make_unique<hal::SteppedClock>();
    else
      b.own_clock = std::make_unique<hal::MonotonicClock>();
    b.period_s = cfg.period_ms.value_or(lockstep ? 40.0 : 20.0) / 1e3;
  } else {
    for (std::size_t i = 0; i < cfg.arms.size(); ++i) {
      const auto& a = cfg.arms[i];
      auto c = dxl_config(a.name, a.bus, a.port, a.calibration, margin_ms,
                          where + " arms[" + std::to_string(i) + "]");
      c.commanded = a.commanded;
      c.bus_watchdog_ms = cfg.bus_watchdog_ms.value_or(c.bus_watchdog_ms);
      b.dxl_arms.push_back(std::make_unique<hal::DxlArm>(std::move(c)));
    }
    b.own_clock = std::make_unique<hal::MonotonicClock>();
    b.period_s = cfg.period_ms.value_or(20.0) / 1e3;
  }
  b.clock = b.own_clock.get();
  // Leader arms last: the episode records the loop's leading joints (the robot's), and a
  // leader's joints are the action, not an observation.
  std::stable_partition(b.dxl_arms.begin(), b.dxl_arms.end(),
                        [](const auto& a) { return !is_leader(a->name()); });
  for (auto& a : b.dxl_arms) {
    a->set_clock(b.clock);  // states stamped on the loop's clock
    b.arms.push_back(a.get());
  }
  return b;
}

namespace {

std::map<std::string, ControllerFactory>& registry() {
  static std::map<std::string, ControllerFactory> r;
  return r;
}

// Keeps every tick in memory (preallocated), written out as trajectory.csv after the loop.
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

// The one stage tracker: the in-process world's stage after every tick (no allocation), and the
// whole simulation state for an episode that asks for it (the 2-arm re-render).
class StageSink final : public host::TickSink {
 public:
  StageSink(const sim::World* world, std::size_t capacity, host::EpisodeRecorder* all_qpos_to)
      : world_(world), all_qpos_to_(all_qpos_to) {
    stages_.reserve(capacity);
  }
  void on_tick(const host::TickRecord&) noexcept override {
    if (!world_) return;
    const int stage = world_->stage();
    last_.store(stage, std::memory_order_relaxed);
    if (stages_.size() < stages_.capacity()) stages_.push_back(stage);
    if (all_qpos_to_)
      all_qpos_to_->stage_extra(
          0, std::span<const double>(world_->data()->qpos,
                                     static_cast<std::size_t>(world_->qpos_count())));
  }
  const std::vector<int>& stages() const { return stages_; }
  int last() const noexcept { return last_.load(std::memory_order_relaxed); }

 private:
  std::atomic<int> last_{-1};
  const sim::World* world_;
  host::EpisodeRecorder* all_qpos_to_;
  std::vector<int> stages_;
};

// Hands the episode only the ticks of a teleop episode (from the start gesture to the stop).
class TeleopGate final : public host::TickSink {
 public:
  TeleopGate(const host::teleop::TeleopController& c, host::TickSink& inner)
      : c_(c), inner_(inner) {}
  void on_tick(const host::TickRecord& r) noexcept override {
    if (c_.recording()) inner_.on_tick(r);
  }
  bool failed() const noexcept override { return inner_.failed(); }

 private:
  const host::teleop::TeleopController& c_;
  host::TickSink& inner_;
};

// "data/episode_{n}.hdf5" (or a telemetry log's name): the first n with neither the file nor its
// .partial on disk, so running a config again adds a file instead of refusing to overwrite one.
std::string numbered_path_for(const std::string& pattern) {
  const auto at = pattern.find("{n}");
  if (at == std::string::npos) return pattern;
  for (int n = 0;; ++n) {
    std::string p = pattern;
    p.replace(at, 3, std::to_string(n));
    std::error_code ec;
    if (!fs::exists(p, ec) && !fs::exists(p + ".partial", ec)) return p;
  }
}

// Writes a whole file and says whether it is whole (a full disk fails the flush or the close).
bool write_file(const fs::path& path, const std::string& text, std::vector<std::string>& errors) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (f) return true;
  errors.push_back("could not write " + path.string() + " (disk full?)");
  return false;
}

std::string black_box_text(const host::Loop& loop, const Backend& b) {
  json rows = json::array();
  for (const auto& e : loop.black_box()) {
    json st = json::array();
    for (std::size_t a = 0; a < b.arms.size(); ++a)
      st.push_back(hal::io_status_name(e.read_status[a]));
    rows.push_back(
        {{"tick", e.tick},
         {"t", e.now_ns / 1e9},
         {"work_us", e.work_ns / 1e3},
         {"read", st},
         {"position", std::vector<double>(e.position.begin(), e.position.begin() + e.joints)},
         {"command", std::vector<double>(e.command.begin(), e.command.begin() + e.joints)}});
  }
  json arms = json::array();
  for (hal::Arm* a : b.arms)
    arms.push_back(
        {{"name", a->name()}, {"state", hal::arm_state_name(a->state())}, {"why", a->why()}});
  return json({{"why", loop.why()}, {"joints", b.joint_names()}, {"arms", arms}, {"ticks", rows}})
             .dump(1) +
         "\n";
}

std::string trajectory_text(const std::vector<std::string>& names,
                            const std::vector<host::TickRecord>& rows) {
  std::ostringstream csv;
  csv.precision(17);
  csv << "tick,t";
  for (const auto& nm : names)
    csv << ",q_" << nm;
  for (const auto& nm : names)
    csv << ",cmd_" << nm;
  csv << "\n";
  for (const auto& r : rows) {
    csv << r.tick << "," << r.now_ns / 1e9;
    for (int k = 0; k < r.joints; ++k)
      csv << "," << r.position[k];
    for (int k = 0; k < r.joints; ++k)
      csv << "," << r.command[k];
    csv << "\n";
  }
  return csv.str();
}

}  // namespace

void register_controller(const std::string& type, ControllerFactory factory) {
  registry()[type] = std::move(factory);
}
bool has_controller(const std::string& type) {
  return registry().count(type) > 0;
}

struct Session::Parts {
  Backend backend;
  host::LoopConfig lc;
  std::unique_ptr<host::KinSolver> ik;
  std::unique_ptr<ScriptedDemo> scripted;  // owns the waypoints the controller plays
  std::unique_ptr<host::teleop::Source> teleop_source;
  host::teleop::TeleopController* teleop = nullptr;  // owned by `controller`
  std::unique_ptr<TeleopGate> teleop_gate;
  std::vector<std::shared_ptr<void>> keep;
  std::unique_ptr<host::Controller> controller;
  std::unique_ptr<host::EpisodeRecorder> episode;
  std::unique_ptr<host::LcmTelemetry> telemetry;
  std::unique_ptr<MemoryRecorder> memory;
  std::unique_ptr<StageSink> stages;
  std::unique_ptr<host::TeeSink> tee;
  std::unique_ptr<host::Loop> loop;
};

Session::Session(const RunConfig& config, std::string where, SessionHooks* hooks,
                 ControllerFactory controller, host::teleop::Source* teleop_source)
    : config_(config), where_(std::move(where)), hooks_(hooks), parts_(std::make_unique<Parts>()) {
  config_.validate(where_);
  const ControllerConfig& ctl = config_.controller;
  if (!controller && !is_builtin_controller(ctl.type) && !has_controller(ctl.type))
    throw ConfigError(where_ + ": controller.type " + ctl.type +
                      " is not in this program (a build without libtorch has no act)");
  // Read what can be wrong in files before any process or port is opened.
  std::vector<std::vector<double>> replay_rows;
  std::vector<host::teleop::TimedMessage> teleop_trace;
  if (ctl.type == "teleop" && !controller && !teleop_source) {
    // Leader arms alone (no headset, no controllers) need no input stream.
    const bool needs_input = ctl.teleop.head || ctl.teleop.hands == "controllers";
    if (needs_input && ctl.teleop.trace.empty() && ctl.teleop.inputs_from.empty())
      throw ConfigError(where_ +
                        ": controller.teleop: give \"trace\" (a recorded input trace, CSV) or "
                        "\"inputs_from\" (a teleop episode to replay)");
    if (!ctl.teleop.trace.empty())
      teleop_trace = read_teleop_trace(ctl.teleop.trace);
    else if (!ctl.teleop.inputs_from.empty())
      teleop_trace = read_teleop_inputs(ctl.teleop.inputs_from);
  }
  if (ctl.type == "replay") try {
      replay_rows = ctl.rows.empty() ? read_number_rows(ctl.actions) : ctl.rows;
    } catch (const ConfigError& e) {
      throw ConfigError(where_ + ": controller.actions: " + e.what());
    }

  Parts& p = *parts_;
  p.backend = make_backend(config_, where_);
  Backend& b = p.backend;
  if (hooks_) hooks_->wrap(b);
  p.lc.period_ns = static_cast<std::int64_t>(std::llround(b.period_s * 1e9));
  p.lc.max_ticks = config_.ticks;
  p.lc.max_step = config_.max_step_rad.value_or(p.lc.max_step);
  // The safety envelope's speeds, joint by joint from the robot description (the positions come
  // from each arm's own limits: the model's in simulation, the servos' after calibration).
  for (std::size_t a = 0; a < b.arms.size() && a < p.lc.envelope.size(); ++a)
    for (int j = 0; j < b.arms[a]->joint_count() && j < hal::kMaxArmJoints; ++j) {
      const auto m = protocol::motion_limits(b.arms[a]->joint_name(j));
      auto& e = p.lc.envelope[a][static_cast<std::size_t>(j)];
      e.max_velocity = m.velocity * config_.speed_scale;
      e.max_acceleration = m.acceleration * config_.speed_scale;
    }
  p.lc.max_stale_ticks = config_.max_stale_ticks.value_or(p.lc.max_stale_ticks);
  p.lc.watchdog_ticks = config_.watchdog_ticks.value_or(p.lc.watchdog_ticks);
  p.lc.stop_on_sink_failure = config_.record.on_error == "stop";

  // The IK stage: every arm with a chain (left, right, middle) can take Cartesian targets.
  std::vector<std::string_view> arm_names;
  for (hal::Arm* a : b.arms)
    arm_names.push_back(a->name());
  p.ik = std::make_unique<host::KinSolver>(host::KinSolver::for_arm_names(arm_names));
  p.ik->set_position_integral(config_.ik.position_integral);
  p.ik->set_manipulator_dls(config_.ik.manipulator_dls);
  if (config_.ik.av_gain) p.ik->set_av_gains(*config_.ik.av_gain, b.period_s);
  if (config_.ik.forearm_roll_limit > 0)
    for (std::size_t a = 0; a < arm_names.size(); ++a)
      if (arm_names[a] == "left" || arm_names[a] == "right")
        p.ik->narrow_limits(static_cast<int>(a), 3, -config_.ik.forearm_roll_limit,
                            config_.ik.forearm_roll_limit);

  if (controller) {
    p.controller = controller(ControllerContext{ctl, b, p.lc, where_}, p.keep);
  } else if (ctl.type == "hold") {
    p.controller = std::make_unique<host::HoldController>();
  } else if (ctl.type == "replay") {
    p.controller = std::make_unique<host::ReplayController>(std::move(replay_rows));
  } else if (ctl.type == "look_at") {
    const auto it = std::find(arm_names.begin(), arm_names.end(), ctl.arm);
    if (it == arm_names.end())
      throw ConfigError(where_ + ": controller.arm '" + ctl.arm + "' is not an arm of this run");
    p.controller = std::make_unique<host::GazeController>(
        static_cast<int>(it - arm_names.begin()), ctl.points, ctl.ticks_per_point, ctl.distance);
  } else if (ctl.type == "wave") {
    p.controller =
        std::make_unique<host::WaveController>(ctl.amplitude, ctl.frequency_hz, b.period_s);
  } else if (ctl.type == "teleop") {
    std::vector<std::string> names(arm_names.begin(), arm_names.end());
    const std::size_t trace_size = teleop_trace.size();
    if (!teleop_source) {
      p.teleop_source = std::make_unique<host::teleop::TraceSource>(std::move(teleop_trace));
      teleop_source = p.teleop_source.get();
    }
    // Room for every message of the trace, or 10 minutes at 120 Hz.
    auto c = std::make_unique<host::teleop::TeleopController>(
        teleop_arms(names), teleop_params(ctl.teleop, b.period_s), *teleop_source,
        std::max<std::size_t>(trace_size + 16, 72000));
    p.teleop = c.get();
    p.controller = std::move(c);
  } else if (ctl.type == "scripted") {
    p.scripted = std::make_unique<ScriptedDemo>(b.sim->world(), b.period_s, ctl.tail_s);
    p.controller = p.scripted->make_controller();
  } else {
    try {
      p.controller = registry().at(ctl.type)(ControllerContext{ctl, b, p.lc, where_}, p.keep);
    } catch (const ConfigError&) {
      throw;
    } catch (const std::exception& e) {
      throw ConfigError(where_ + ": controller (" + ctl.type + "): " + e.what());
    }
  }

  if (!config_.out.empty()) {
    fs::create_directories(config_.out);
    // A run that dies must not leave the last run's report looking like its own.
    fs::remove(fs::path(config_.out) / "timing.json");
  }
  if (!config_.record.episode.empty()) {
    host::EpisodeInfo info;
    info.path = numbered_path_for(config_.record.episode);
    info.task = config_.task;
    info.seed = config_.seed;
    info.fps = 1.0 / b.period_s;
    info.sim = b.kind != "dxl";
    info.backend = b.kind;
    for (hal::Arm* a : b.arms)  // the robot's joints; leader arms (last) are not recorded
      for (int j = 0; j < a->joint_count() && !is_leader(a->name()); ++j)
        info.joint_names.push_back(protocol::qualified_joint(a->name(), a->joint_name(j)));
    for (hal::Camera* c : b.cameras)
      info.cameras.push_back({std::string(c->name()), c->width(), c->height()});
    info.compression = config_.record.compression;
    info.queue_ticks = config_.record.queue_ticks;
    info.wait_when_full = b.clock->simulated();
    info.durable = config_.record.durable;
    info.flush_s = config_.record.flush_s;
    if (config_.record.all_qpos && b.sim) info.extras = {{"all_qpos", b.sim->world().qpos_count()}};
    try {
      p.episode = std::make_unique<host::EpisodeRecorder>(info);
    } catch (const std::runtime_error& e) {
      throw ConfigError(where_ + ": record: " + e.what());
    }
  }
  if (config_.telemetry) {
    host::TelemetryConfig tc;
    tc.url = config_.telemetry->url;
    tc.prefix = config_.telemetry->prefix;
    tc.log_path = numbered_path_for(config_.telemetry->log);
    try {
      p.telemetry = std::make_unique<host::LcmTelemetry>(tc);
    } catch (const std::runtime_error& e) {
      throw ConfigError(where_ + ": " + e.what());
    }
  }
  // Enough rows for the run: the ticks asked for, or the scripted plan's length.
  std::size_t capacity = config_.ticks > 0 ? static_cast<std::size_t>(config_.ticks) : 0;
  if (capacity == 0 && p.scripted) capacity = p.scripted->max_ticks();
  if (capacity == 0) capacity = 100000;
  if (!config_.out.empty()) p.memory = std::make_unique<MemoryRecorder>(capacity);
  p.stages = std::make_unique<StageSink>(b.sim ? &b.sim->world() : nullptr, capacity,
                                         config_.record.all_qpos ? p.episode.get() : nullptr);
  // The stage sink runs first: it stages the tick's all_qpos row before the recorder takes it.
  host::TickSink* episode_sink = p.episode.get();
  if (p.teleop && p.episode) {
    p.teleop_gate = std::make_unique<TeleopGate>(*p.teleop, *p.episode);
    episode_sink = p.teleop_gate.get();
  }
  p.tee = std::make_unique<host::TeeSink>(
      std::vector<host::TickSink*>{p.stages.get(), p.memory.get(), episode_sink, p.telemetry.get(),
                                   hooks_ ? hooks_->sink() : nullptr});
  p.loop =
      std::make_unique<host::Loop>(p.lc, b.arms, b.cameras, *b.clock, *p.controller, p.tee.get());
  p.loop->set_cartesian_solver(p.ik.get());
}

Session::~Session() = default;

Backend& Session::backend() noexcept {
  return parts_->backend;
}
const host::Loop& Session::loop() const noexcept {
  return *parts_->loop;
}
host::teleop::TeleopController* Session::teleop() noexcept {
  return parts_->teleop;
}
host::LcmTelemetry* Session::telemetry() noexcept {
  return parts_->telemetry.get();
}
int Session::latest_stage() const noexcept {
  return parts_->stages ? parts_->stages->last() : -1;
}

RunReport Session::run(const std::atomic<bool>* stop) {
  Parts& p = *parts_;
  Backend& b = p.backend;
  RunReport r;
  host::RealtimeConfig rt;
  host::parse_realtime_mode(config_.realtime.mode, rt.mode);
  rt.fifo_priority = config_.realtime.fifo_priority;
  rt.lock_memory = config_.realtime.lock_memory;
  rt.cpus = config_.realtime.cpus;
  const host::RealtimeResult rt_result = host::apply_realtime(rt);
  if (!rt_result.ok) {
    r.why = "realtime.mode is \"require\" and not everything was granted: not starting (" +
            (rt_result.refused.empty() ? std::string("?") : rt_result.refused.front()) + ")";
    r.json = {{"stop", host::stop_reason_name(r.stop)},
              {"why", r.why},
              {"realtime", {{"granted", rt_result.granted}, {"refused", rt_result.refused}}}};
    return r;
  }

  const hal::MonotonicClock wall;
  const std::int64_t started = wall.now_ns();
  r.stop = p.loop->run(stop);
  r.wall_s = static_cast<double>(wall.now_ns() - started) / 1e9;
  const host::Loop& loop = *p.loop;
  r.why = loop.why();
  r.ticks = loop.ticks();
  const bool loop_ok = r.stop == host::StopReason::kTicksDone ||
                       r.stop == host::StopReason::kControllerFinished ||
                       r.stop == host::StopReason::kStopRequested;
  if (p.telemetry) p.telemetry->drain();  // every tick out, so a hook's last words come after
  if (hooks_) hooks_->stopping();
  if (p.telemetry) p.telemetry->finish();
  r.stages = p.stages->stages();
  // The stage of a run is the stage at its last recorded tick, where the backend knows it every
  // tick (sim): what the episode holds, what a replay of it reaches, what a policy is judged on.
  r.stage = r.stages.empty() ? b.stage() : r.stages.back();
  if (b.sim) r.max_stage = b.sim->world().max_stage();
  const int recorded_stage = r.stage;
  if (p.episode) {
    p.episode->set_attribute("stop", host::stop_reason_name(r.stop));
    if (recorded_stage >= 0)
      p.episode->set_attribute("stage", static_cast<std::int64_t>(recorded_stage));
    if (p.scripted) {
      p.episode->set_attribute("max_stage", static_cast<std::int64_t>(r.max_stage));
      p.episode->set_attribute("success",
                               static_cast<std::int64_t>(recorded_stage == r.max_stage ? 1 : 0));
    }
    // A scripted demonstration that did not run to its end is no demonstration: it stays .partial.
    bool keep = !p.scripted || r.stop == host::StopReason::kControllerFinished;
    if (p.teleop) {
      // Nothing recorded (no start gesture) or thrown away by the operator: no episode.
      const auto& st = p.teleop->status();
      keep = st.episode_ticks > 0 && st.phase != host::teleop::Phase::kDiscarded;
      if (keep) {
        // The operator's input as it came (rejected messages too): the session replays from it.
        p.episode->add_table("teleop/messages", teleop_log_columns(),
                             teleop_log_values(p.teleop->log()));
        p.episode->set_attribute("teleop_phase", std::string(host::teleop::phase_name(st.phase)));
        p.episode->set_attribute("teleop_first_tick", p.teleop->first_recorded_tick());
        p.episode->set_attribute("teleop_dropped_messages", p.teleop->log_dropped());
      } else {
        p.episode->discard();
      }
    }
    if (r.stop == host::StopReason::kStartFailed) {
      p.episode->discard();  // nothing ran: no 0-tick episode under the run's name
    } else if (keep) {
      if (p.episode->finish())
        r.episode_path = p.episode->path();
      else
        r.episode_error = p.episode->error();
    }
    r.recorded_ticks = p.episode->recorded();
    r.episode_write_s = static_cast<double>(p.episode->write_ns()) / 1e9;
  }
  r.ok = loop_ok && r.episode_error.empty();

  const fs::path out(config_.out);
  if (!config_.out.empty() && !loop_ok && r.stop != host::StopReason::kStartFailed &&
      r.stop != host::StopReason::kSinkFailed) {
    r.black_box = (out / "black_box.json").string();
    if (!write_file(r.black_box, black_box_text(loop, b), r.file_errors)) r.black_box.clear();
  }
  if (p.memory && r.stop != host::StopReason::kStartFailed) {
    r.trajectory = (out / "trajectory.csv").string();
    if (!write_file(r.trajectory, trajectory_text(b.joint_names(), p.memory->rows()),
                    r.file_errors))
      r.trajectory.clear();
  }

  const auto& t = loop.timing();
  const auto& sc = loop.safety();
  const double sim_s = static_cast<double>(t.ticks) * b.period_s;
  json report = {{"backend", b.kind},
                 {"task", config_.task},
                 {"seed", config_.seed},
                 {"controller", p.controller->name()},
                 {"stop", host::stop_reason_name(r.stop)},
                 {"why", r.why},
                 {"ticks", t.ticks},
                 {"period_ms", p.lc.period_ns / 1e6},
                 {"cameras_rendered", b.cameras.size()},
                 {"real_time_factor", r.wall_s > 0 ? sim_s / r.wall_s : 0.0},
                 {"overruns", t.overruns},
                 {"skipped_ticks", t.skipped_ticks},
                 {"stage", r.stage},
                 {"realtime", {{"granted", rt_result.granted}, {"refused", rt_result.refused}}},
                 {"safety",
                  {{"non_finite_commands", sc.non_finite_commands},
                   {"limit_clips", sc.limit_clips},
                   {"step_clips", sc.step_clips},
                   {"envelope_clips", sc.envelope_clips},
                   {"watchdog_holds", sc.watchdog_holds},
                   {"stale_reads", sc.stale_reads},
                   {"stale_frames", sc.stale_frames},
                   {"ik_solves", sc.ik_solves},
                   {"ik_failures", sc.ik_failures}}},
                 {"stages", stages_json(t)},
                 {"trajectory", r.trajectory},
                 {"dropped_records", p.memory ? p.memory->dropped() : 0}};
  if (b.sim && b.sim->steps() > 0) {
    const double n = static_cast<double>(b.sim->steps());
    report["sim_ms_per_tick"] = {{"physics", b.sim->physics_ns() / n / 1e6},
                                 {"render", b.sim->render_ns() / n / 1e6}};
  }
  if (p.episode) {
    const double n = std::max<double>(1.0, static_cast<double>(p.episode->recorded()));
    report["episode_ms_per_tick"] = {{"copy_in_tick", p.episode->copy_ns() / n / 1e6},
                                     {"hdf5_write_thread", p.episode->write_ns() / n / 1e6}};
    report["episode"] = {{"path", r.episode_path},
                         {"recorded_ticks", p.episode->recorded()},
                         {"dropped_ticks", p.episode->dropped()},
                         {"error", r.episode_error},
                         {"partial", r.episode_path.empty() ? p.episode->partial_path() : ""}};
  }
  if (!r.black_box.empty()) report["black_box"] = r.black_box;
  if (p.teleop) {
    report["teleop"] = teleop_status_json(p.teleop->status());
    report["teleop"]["first_recorded_tick"] = p.teleop->first_recorded_tick();
  }
  if (p.telemetry)
    report["telemetry"] = {{"published_ticks", p.telemetry->published()},
                           {"dropped_ticks", p.telemetry->dropped()}};
  if (b.fwsim) {
    try {
      const auto st = json::parse(b.fwsim->command("status"));
      if (st.contains("physics")) report["firmware_sim"] = st["physics"];
    } catch (const std::exception&) {
    }
  }
  if (!r.file_errors.empty()) report["file_errors"] = r.file_errors;
  if (hooks_) hooks_->report(loop, p.controller->name(), report);
  if (!config_.out.empty()) {
    r.timing_file = (out / "timing.json").string();
    if (!write_file(r.timing_file, report.dump(2) + "\n", r.file_errors)) r.timing_file.clear();
  }
  if (!r.file_errors.empty()) r.ok = false;
  r.json = std::move(report);
  return r;
}

}  // namespace avaloha::app
