// `avaloha run --config FILE`: the host loop from a config file, on one of three backends: the
// in-process simulation (lockstep), firmware-sim with MuJoCo behind the servos (HIL lockstep over
// pseudo-terminals), or Dynamixel arms on serial ports (hardware, absolute deadlines). Writes the
// trajectory, the timing report, an HDF5 episode when asked, and the black box on an error stop.
// Ctrl-C finishes the tick in flight, saves, and turns torque off.
#include <unistd.h>

#include <algorithm>
#include <array>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <set>

#include "common.hpp"
#include "hal/dxl_arm.hpp"
#include "hal/uvc_camera.hpp"
#include "host/controllers.hpp"
#ifdef AVALOHA_WITH_ACT
#include "host/act/policy_controller.hpp"
#endif
#include "host/episode_recorder.hpp"
#include "host/kin_solver.hpp"
#include "host/lcm_telemetry.hpp"
#include "host/loop.hpp"
#include "host/realtime.hpp"
#include "run_hooks.hpp"
#include "sim/robot.hpp"
#include "timing_report.hpp"
#include "tools/fwsim_process.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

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

void only_keys(const json& j, const std::set<std::string>& known, const std::string& where) {
  if (!j.is_object()) throw UsageError(where + " must be a JSON object");
  for (const auto& [k, _] : j.items()) {
    if (known.count(k)) continue;
    std::string list;
    for (const auto& n : known)
      list += " " + n;
    throw UsageError(where + ": unknown key '" + k + "'; known:" + list);
  }
}

// What the loop runs on; owns whichever backend the config chose.
struct Backend {
  std::string kind;
  std::unique_ptr<sim::SimRobot> sim;
  std::optional<tools::FirmwareSimProcess> fwsim;
  std::vector<std::unique_ptr<hal::DxlArm>> dxl_arms;
  std::vector<std::unique_ptr<hal::UvcDevice>> uvc;
  std::unique_ptr<hal::Clock> own_clock;
  std::vector<hal::Arm*> arms;
  std::vector<hal::Camera*> cameras;
  hal::Clock* clock = nullptr;
  double period_s = 0.04;

  // The task's stage reached, when the backend knows it (-1 otherwise).
  int stage() {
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
};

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
      throw UsageError(where + ": " + e.what());
    }
  } else {
    auto d = hal::default_calibration(bus_name);
    if (!d)
      throw UsageError(where + ": arm '" + name +
                       "' needs a \"calibration\" file (no default for "
                       "bus '" +
                       bus_name +
                       "'; defaults: puppet_left, puppet_right, "
                       "puppet_middle, master_left, master_right)");
    c.calibration = *d;
  }
  return c;
}

Backend make_backend(const json& cfg, const std::string& where, const std::string& task,
                     std::uint64_t seed) {
  Backend b;
  b.kind = get<std::string>(cfg, "backend", "sim", where);
  const json cams = cfg.value("cameras", json::object());
  only_keys(cams, {"render", "width", "height", "devices"}, where + " cameras");
  if (b.kind == "sim") {
    sim::SimRobotOptions so;
    so.task = task;
    so.seed = seed;
    so.render = get<bool>(cams, "render", false, where + " cameras");
    so.width = get<int>(cams, "width", 320, where + " cameras");
    so.height = get<int>(cams, "height", 240, where + " cameras");
    if (so.width < 16 || so.height < 16 || so.width > 1280 || so.height > 960)
      throw UsageError(where + ": cameras.width/height must be 16..1280 / 16..960");
    b.sim = std::make_unique<sim::SimRobot>(so);
    b.arms.assign(b.sim->arms().begin(), b.sim->arms().end());
    b.cameras.assign(b.sim->cameras().begin(), b.sim->cameras().end());
    b.clock = &b.sim->clock();
    b.period_s = b.sim->control_period();
    return b;
  }
  if (get<bool>(cams, "render", false, where + " cameras"))
    throw UsageError(where +
                     ": cameras.render is for the sim backend; hil and dxl take "
                     "cameras.devices");
  if (cams.contains("devices")) {
    if (!cams["devices"].is_array())
      throw UsageError(where +
                       ": cameras.devices must be a list of {name, device, width, height, "
                       "fps, stereo}");
    for (std::size_t i = 0; i < cams["devices"].size(); ++i) {
      const json& d = cams["devices"][i];
      const std::string w = where + " cameras.devices[" + std::to_string(i) + "]";
      only_keys(d, {"name", "device", "width", "height", "fps", "stereo"}, w);
      hal::UvcConfig uc;
      uc.name = get<std::string>(d, "name", "", w);
      uc.device = get<std::string>(d, "device", "", w);
      uc.width = get<int>(d, "width", 640, w);
      uc.height = get<int>(d, "height", 480, w);
      uc.fps = get<double>(d, "fps", 30.0, w);
      uc.stereo = get<bool>(d, "stereo", false, w);
      if (uc.name.empty() || uc.device.empty()) throw UsageError(w + ": needs name and device");
      std::string why;
      auto dev = hal::UvcDevice::open(uc, why);
      if (!dev) throw UsageError(w + ": " + why);
      for (int c = 0; c < dev->camera_count(); ++c)
        b.cameras.push_back(&dev->camera(c));
      b.uvc.push_back(std::move(dev));
    }
  }
  const double margin_ms = get<double>(cfg, "bus_margin_ms", b.kind == "hil" ? 200.0 : 2.0, where);
  if (b.kind == "hil") {
    const json fw = cfg.value("firmware_sim", json::object());
    only_keys(fw, {"executable", "faults", "lockstep_timeout_ms", "wire_timing"},
              where + " firmware_sim");
    std::vector<std::string> args = {
        "--bus",          "puppet_left=vx300s", "--bus",     "puppet_right=vx300s",
        "--bus",          "puppet_middle=av7",  "--physics", task,
        "--physics-seed", std::to_string(seed)};
    // Arms connect through stable links (as udev's on the robot): a vanished pty's number can be
    // handed to another program, and a reconnect by number would take that one.
    const auto links =
        (fs::temp_directory_path() / ("avaloha_hil_" + std::to_string(::getpid()))).string();
    args.push_back("--link-dir");
    args.push_back(links);
    args.push_back("--lockstep-timeout-ms");
    args.push_back(std::to_string(get<int>(fw, "lockstep_timeout_ms", 2000, where)));
    // Replies held for their wire time at 1 Mbps, so bus round trips look like the robot's.
    if (get<bool>(fw, "wire_timing", false, where + " firmware_sim"))
      args.push_back("--wire-timing");
    for (const auto& f : get<std::vector<std::string>>(fw, "faults", {}, where + " firmware_sim")) {
      args.push_back("--fault");
      args.push_back(f);
    }
    auto p = tools::FirmwareSimProcess::start(
        get<std::string>(fw, "executable", tools::FirmwareSimProcess::default_executable(), where),
        args);
    if (!p) throw UsageError(where + ": " + p.error());
    b.fwsim.emplace(std::move(p.value()));
    for (const auto& [arm, bus] :
         {std::pair{"left", "puppet_left"}, std::pair{"right", "puppet_right"},
          std::pair{"middle", "puppet_middle"}}) {
      b.dxl_arms.push_back(std::make_unique<hal::DxlArm>(
          dxl_config(arm, bus, links + "/ttyDXL_" + bus, "", margin_ms, where)));
    }
    b.own_clock = std::make_unique<hal::SteppedClock>();
    b.period_s = get<double>(cfg, "period_ms", 40.0, where) / 1e3;
  } else if (b.kind == "dxl") {
    if (!cfg.contains("arms") || !cfg["arms"].is_array() || cfg["arms"].empty())
      throw UsageError(where +
                       ": the dxl backend needs \"arms\": [{\"name\": \"left\", \"port\": "
                       "\"/dev/ttyDXL_puppet_left\"}, ...]");
    for (std::size_t i = 0; i < cfg["arms"].size(); ++i) {
      const json& a = cfg["arms"][i];
      const std::string w = where + " arms[" + std::to_string(i) + "]";
      only_keys(a, {"name", "port", "bus", "calibration", "commanded"}, w);
      const auto name = get<std::string>(a, "name", "", w);
      const auto port = get<std::string>(a, "port", "", w);
      if (name.empty() || port.empty()) throw UsageError(w + ": needs \"name\" and \"port\"");
      auto c = dxl_config(name, get<std::string>(a, "bus", "puppet_" + name, w), port,
                          get<std::string>(a, "calibration", "", w), margin_ms, w);
      c.commanded = get<bool>(a, "commanded", true, w);
      b.dxl_arms.push_back(std::make_unique<hal::DxlArm>(std::move(c)));
    }
    b.own_clock = std::make_unique<hal::MonotonicClock>();
    b.period_s = get<double>(cfg, "period_ms", 20.0, where) / 1e3;
  } else {
    throw UsageError(where + ": backend '" + b.kind + "': use sim, hil or dxl");
  }
  if (!(b.period_s >= 1e-4 && b.period_s <= 1.0))
    throw UsageError(where + ": period_ms must be 0.1..1000");
  for (auto& a : b.dxl_arms)
    b.arms.push_back(a.get());
  b.clock = b.own_clock.get();
  return b;
}

std::vector<std::string> joint_names(const Backend& b) {
  std::vector<std::string> names;
  for (hal::Arm* a : b.arms)
    for (int j = 0; j < a->joint_count(); ++j) {
      std::string n(a->joint_name(j));
      if (b.kind != "sim") n = std::string(a->name()) + "_" + n;  // sim names carry the arm
      names.push_back(n);
    }
  return names;
}

void write_black_box(const host::Loop& loop, const Backend& b, const fs::path& path) {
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
  std::ofstream(path)
      << json({{"why", loop.why()}, {"joints", joint_names(b)}, {"arms", arms}, {"ticks", rows}})
             .dump(1)
      << "\n";
}

// "data/episode_{n}.hdf5": the first n with neither the episode nor its .partial on disk, so
// running a config again adds an episode instead of refusing to overwrite one.
std::string episode_path_for(const std::string& pattern) {
  const auto at = pattern.find("{n}");
  if (at == std::string::npos) return pattern;
  for (int n = 0;; ++n) {
    std::string p = pattern;
    p.replace(at, 3, std::to_string(n));
    std::error_code ec;
    if (!fs::exists(p, ec) && !fs::exists(p + ".partial", ec)) return p;
  }
}

}  // namespace

json load_run_config(const std::string& config_path) {
  std::ifstream f(config_path);
  if (!f) throw UsageError("--config: cannot read " + config_path);
  try {
    return json::parse(f);
  } catch (const json::parse_error& e) {
    throw UsageError(config_path + " is not valid JSON: " + e.what());
  }
}

int run_config(const json& cfg, const std::string& where, bool as_json, RunHooks* hooks) {
  only_keys(cfg,
            {"backend", "task", "seed", "ticks", "period_ms", "controller", "cameras",
             "max_step_rad", "max_stale_ticks", "watchdog_ticks", "record", "realtime", "arms",
             "firmware_sim", "bus_margin_ms", "telemetry", "out"},
            where);
  const auto kind = get<std::string>(cfg, "backend", "sim", where);
  if (kind != "sim" && kind != "hil" && kind != "dxl")
    throw UsageError(where + ": backend '" + kind + "': use sim, hil or dxl");
  const auto task = get<std::string>(cfg, "task", "peg_insertion", where);
  const auto seed = get<std::uint64_t>(cfg, "seed", 0, where);
  const auto ticks = get<std::int64_t>(cfg, "ticks", 0, where);
  if (ticks < 0)
    throw UsageError(where + ": ticks must be >= 0 (0: until the controller finishes)");
  const std::string out = get<std::string>(cfg, "out", "out/run", where);
  const json ctl = cfg.value("controller", json::object({{"type", "hold"}}));
  only_keys(ctl,
            {"type", "actions", "arm", "points", "ticks_per_point", "distance", "checkpoint",
             "wait_ms", "n_action_steps", "temporal_ensemble"},
            where + " controller");
  const auto type = get<std::string>(ctl, "type", "hold", where + " controller");
  std::unique_ptr<host::Controller> controller;
  std::string look_at_arm;
  std::vector<std::array<double, 3>> look_at_points;
  int look_at_ticks = 0;
  double look_at_distance = 0;
  if (type == "hold") {
    if (ticks == 0) throw UsageError(where + ": a hold run needs ticks > 0");
    controller = std::make_unique<host::HoldController>();
  } else if (type == "replay") {
    controller = std::make_unique<host::ReplayController>(
        read_number_rows(get<std::string>(ctl, "actions", "", where + " controller")));
  } else if (type == "look_at") {
    look_at_arm = get<std::string>(ctl, "arm", "middle", where + " controller");
    const auto points =
        get<std::vector<std::array<double, 3>>>(ctl, "points", {}, where + " controller");
    if (points.empty())
      throw UsageError(where + ": controller.points: give [[x, y, z], ...] in metres (world)");
    controller = std::make_unique<host::GazeController>(
        -1, points, get<int>(ctl, "ticks_per_point", 25, where + " controller"),
        get<double>(ctl, "distance", 0.3, where + " controller"));
    look_at_points = points;
    look_at_ticks = get<int>(ctl, "ticks_per_point", 25, where + " controller");
    look_at_distance = get<double>(ctl, "distance", 0.3, where + " controller");
  } else if (type == "act") {
    if (ticks == 0) throw UsageError(where + ": an act run needs ticks > 0");
#ifndef AVALOHA_WITH_ACT
    throw UsageError(where + ": controller.type act needs a build with libtorch (AVALOHA_ACT)");
#endif
  } else {
    throw UsageError(where + ": controller.type '" + type + "': use hold, replay, look_at or act");
  }
  host::RealtimeConfig rt;
  const json rtj = cfg.value("realtime", json::object());
  only_keys(rtj, {"mode", "fifo_priority", "lock_memory", "cpus"}, where + " realtime");
  if (!host::parse_realtime_mode(get<std::string>(rtj, "mode", "off", where), rt.mode))
    throw UsageError(where + ": realtime.mode must be off, ignore or require");
  rt.fifo_priority = get<int>(rtj, "fifo_priority", 0, where);
  if (rt.fifo_priority < 0 || rt.fifo_priority > 99)
    throw UsageError(where + ": realtime.fifo_priority must be 0..99");
  rt.lock_memory = get<bool>(rtj, "lock_memory", false, where);
  rt.cpus = get<std::vector<int>>(rtj, "cpus", {}, where);
  const json rec = cfg.value("record", json::object());
  only_keys(rec, {"episode", "compression", "queue_ticks"}, where + " record");

  Backend backend = make_backend(cfg, where, task, seed);
  if (hooks) {
    RunProbeContext ctx{backend.kind,   backend.arms,      backend.cameras, {},
                        *backend.clock, backend.sim.get(), backend.period_s};
    for (auto& a : backend.dxl_arms)
      ctx.dxl.push_back(a.get());
    hooks->wrap(ctx);
  }
  host::LoopConfig lc;
  lc.period_ns = static_cast<std::int64_t>(std::llround(backend.period_s * 1e9));
  lc.max_ticks = ticks;
  lc.max_step = get<double>(cfg, "max_step_rad", lc.max_step, where);
  lc.max_stale_ticks = get<int>(cfg, "max_stale_ticks", lc.max_stale_ticks, where);
  lc.watchdog_ticks = get<int>(cfg, "watchdog_ticks", lc.watchdog_ticks, where);
  if (!(lc.max_step > 0) || lc.max_stale_ticks < 0 || lc.watchdog_ticks < 0)
    throw UsageError(where + ": max_step_rad must be > 0, max_stale_ticks and watchdog_ticks >= 0");

  fs::create_directories(out);
  std::unique_ptr<host::EpisodeRecorder> episode;
  if (rec.contains("episode")) {
    host::EpisodeInfo info;
    info.path = episode_path_for(get<std::string>(rec, "episode", "", where + " record"));
    info.task = task;
    info.seed = seed;
    info.fps = 1.0 / backend.period_s;
    info.sim = backend.kind != "dxl";
    info.backend = backend.kind;
    info.joint_names = joint_names(backend);
    for (hal::Camera* c : backend.cameras)
      info.cameras.push_back({std::string(c->name()), c->width(), c->height()});
    info.compression = get<int>(rec, "compression", 1, where + " record");
    info.queue_ticks = get<int>(rec, "queue_ticks", 16, where + " record");
    info.wait_when_full = backend.clock->simulated();
    try {
      episode = std::make_unique<host::EpisodeRecorder>(info);
    } catch (const std::runtime_error& e) {
      throw UsageError(where + ": record: " + e.what());
    }
  }
  std::unique_ptr<host::LcmTelemetry> telemetry;
  if (cfg.contains("telemetry")) {
    const json tj = cfg["telemetry"];
    only_keys(tj, {"url", "prefix", "log"}, where + " telemetry");
    host::TelemetryConfig tc;
    tc.url = get<std::string>(tj, "url", tc.url, where + " telemetry");
    tc.prefix = get<std::string>(tj, "prefix", tc.prefix, where + " telemetry");
    tc.log_path = get<std::string>(tj, "log", "", where + " telemetry");
    try {
      telemetry = std::make_unique<host::LcmTelemetry>(tc);
    } catch (const std::runtime_error& e) {
      throw UsageError(where + ": " + e.what());
    }
  }
  MemoryRecorder memory(ticks > 0 ? static_cast<std::size_t>(ticks) : 100000);
  host::TeeSink sink({&memory, episode.get(), telemetry.get(), hooks ? hooks->sink() : nullptr});

  const host::RealtimeResult rt_result = host::apply_realtime(rt);
  for (const auto& r : rt_result.refused)
    std::cerr << "avaloha run: realtime: refused " << r << "\n";
  if (!rt_result.ok) {
    std::cerr << "avaloha run: realtime.mode is \"require\" and not everything was granted: not "
                 "starting\n";
    return 1;
  }

  // The IK stage: every arm with a chain (left, right, middle) can take Cartesian targets.
  std::vector<std::string_view> arm_names;
  for (hal::Arm* a : backend.arms)
    arm_names.push_back(a->name());
  host::KinSolver ik = host::KinSolver::for_arm_names(arm_names);
  if (!look_at_arm.empty()) {
    const auto it = std::find(arm_names.begin(), arm_names.end(), look_at_arm);
    if (it == arm_names.end())
      throw UsageError(where + ": controller.arm '" + look_at_arm + "' is not an arm of this run");
    controller = std::make_unique<host::GazeController>(
        static_cast<int>(it - arm_names.begin()), look_at_points, look_at_ticks, look_at_distance);
  }
#ifdef AVALOHA_WITH_ACT
  // ACT: the checkpoint's policy, fed by this backend's arms and cameras.
  std::unique_ptr<act::ActPolicy> act_policy;
  if (type == "act") {
    const auto dir = get<std::string>(ctl, "checkpoint", "", where + " controller");
    if (dir.empty())
      throw UsageError(where + ": controller.checkpoint: give a checkpoint's pretrained_model/");
    try {
      act_policy = std::make_unique<act::ActPolicy>(act::ActPolicy::load(dir));
      const int n = get<int>(ctl, "n_action_steps", 0, where + " controller");
      if (ctl.contains("temporal_ensemble"))
        act_policy->set_execution(1, get<double>(ctl, "temporal_ensemble", 0.01, where));
      else if (n > 0)
        act_policy->set_execution(n, std::nullopt);
      std::vector<std::string> cams;
      for (hal::Camera* c : backend.cameras)
        cams.emplace_back(c->name());
      std::vector<int> joints;
      for (hal::Arm* a : backend.arms)
        joints.push_back(a->joint_count());
      act::PolicyControllerOptions po;
      // Lockstep: waiting costs nothing and keeps runs deterministic; hardware: half a period.
      po.wait_ns = backend.clock->simulated() ? 30'000'000'000 : lc.period_ns / 2;
      if (ctl.contains("wait_ms"))
        po.wait_ns = static_cast<std::int64_t>(get<double>(ctl, "wait_ms", 0, where) * 1e6);
      controller = std::make_unique<act::PolicyController>(*act_policy, cams, joints, po);
    } catch (const std::exception& e) {
      throw UsageError(where + ": controller (act): " + e.what());
    }
  }
#endif
  host::Loop loop(lc, backend.arms, backend.cameras, *backend.clock, *controller, &sink);
  loop.set_cartesian_solver(&ik);
  std::optional<StopOnSignal> stop_on_signal(std::in_place);
  const hal::MonotonicClock wall;
  const std::int64_t started = wall.now_ns();
  const host::StopReason reason = loop.run(&stop_on_signal->flag());
  const double wall_s = static_cast<double>(wall.now_ns() - started) / 1e9;
  stop_on_signal.reset();

  const bool ok = reason == host::StopReason::kTicksDone ||
                  reason == host::StopReason::kControllerFinished ||
                  reason == host::StopReason::kStopRequested;
  if (telemetry) telemetry->finish();
  const int stage = backend.stage();
  std::string episode_path, episode_error;
  if (episode) {
    episode->set_attribute("stop", host::stop_reason_name(reason));
    if (stage >= 0) episode->set_attribute("stage", static_cast<std::int64_t>(stage));
    if (episode->finish())
      episode_path = episode->path();
    else
      episode_error = episode->error();
  }
  std::string black_box;
  if (!ok && reason != host::StopReason::kStartFailed) {
    black_box = (fs::path(out) / "black_box.json").string();
    write_black_box(loop, backend, black_box);
  }

  const auto traj = fs::path(out) / "trajectory.csv";
  {
    std::ofstream csv(traj);
    csv.precision(17);
    csv << "tick,t";
    const auto names = joint_names(backend);
    for (const auto& nm : names)
      csv << ",q_" << nm;
    for (const auto& nm : names)
      csv << ",cmd_" << nm;
    csv << "\n";
    for (const auto& r : memory.rows()) {
      csv << r.tick << "," << r.now_ns / 1e9;
      for (int k = 0; k < r.joints; ++k)
        csv << "," << r.position[k];
      for (int k = 0; k < r.joints; ++k)
        csv << "," << r.command[k];
      csv << "\n";
    }
  }
  const auto& t = loop.timing();
  const json stages = stages_json(t);
  const auto& sc = loop.safety();
  const double sim_s = static_cast<double>(t.ticks) * backend.period_s;
  json report = {{"backend", backend.kind},
                 {"task", task},
                 {"seed", seed},
                 {"controller", controller->name()},
                 {"stop", host::stop_reason_name(reason)},
                 {"why", loop.why()},
                 {"ticks", t.ticks},
                 {"period_ms", lc.period_ns / 1e6},
                 {"cameras_rendered", backend.cameras.size()},
                 {"real_time_factor", wall_s > 0 ? sim_s / wall_s : 0.0},
                 {"overruns", t.overruns},
                 {"skipped_ticks", t.skipped_ticks},
                 {"stage", stage},
                 {"realtime", {{"granted", rt_result.granted}, {"refused", rt_result.refused}}},
                 {"safety",
                  {{"non_finite_commands", sc.non_finite_commands},
                   {"limit_clips", sc.limit_clips},
                   {"step_clips", sc.step_clips},
                   {"watchdog_holds", sc.watchdog_holds},
                   {"stale_reads", sc.stale_reads},
                   {"stale_frames", sc.stale_frames},
                   {"ik_solves", sc.ik_solves},
                   {"ik_failures", sc.ik_failures}}},
                 {"stages", stages},
                 {"trajectory", traj.string()},
                 {"dropped_records", memory.dropped()}};
  if (backend.sim && backend.sim->steps() > 0) {
    const double n = static_cast<double>(backend.sim->steps());
    report["sim_ms_per_tick"] = {{"physics", backend.sim->physics_ns() / n / 1e6},
                                 {"render", backend.sim->render_ns() / n / 1e6}};
  }
  if (episode) {
    const double n = std::max<double>(1.0, static_cast<double>(episode->recorded()));
    report["episode_ms_per_tick"] = {{"copy_in_tick", episode->copy_ns() / n / 1e6},
                                     {"hdf5_write_thread", episode->write_ns() / n / 1e6}};
    report["episode"] = {{"path", episode_path},
                         {"recorded_ticks", episode->recorded()},
                         {"dropped_ticks", episode->dropped()},
                         {"error", episode_error},
                         {"partial", episode_error.empty() ? "" : episode->partial_path()}};
  }
  if (!black_box.empty()) report["black_box"] = black_box;
  if (telemetry)
    report["telemetry"] = {{"published_ticks", telemetry->published()},
                           {"dropped_ticks", telemetry->dropped()}};
  if (backend.fwsim) {
    try {
      const auto st = json::parse(backend.fwsim->command("status"));
      if (st.contains("physics")) report["firmware_sim"] = st["physics"];
    } catch (const std::exception&) {
    }
  }
  if (hooks) hooks->report(loop, controller->name(), report);
  std::ofstream(fs::path(out) / "timing.json") << report.dump(2) << "\n";
  if (as_json) {
    print_json(report);
  } else if (!hooks || hooks->print_run_summary()) {
    std::cout << "avaloha run: " << t.ticks << " ticks of " << lc.period_ns / 1e6 << " ms ("
              << backend.kind << ", " << task << ", seed " << seed << ", " << controller->name()
              << "), stopped: " << host::stop_reason_name(reason)
              << (loop.why().empty() ? "" : " (" + loop.why() + ")") << "\n";
    print_stages(std::cout, t);
    std::cout << "  " << report["real_time_factor"].get<double>() << "x real time; wrote "
              << traj.string() << " and " << (fs::path(out) / "timing.json").string() << "\n";
    if (!episode_path.empty())
      std::cout << "  episode: " << episode_path << " (" << episode->recorded() << " ticks)\n";
    if (!black_box.empty()) std::cout << "  black box: " << black_box << "\n";
  }
  if (!episode_error.empty()) std::cerr << "avaloha run: episode: " << episode_error << "\n";
  if (!ok)
    std::cerr << "avaloha run: stopped: " << host::stop_reason_name(reason) << ": " << loop.why()
              << (black_box.empty() ? "" : "; the last ticks are in " + black_box) << "\n";
  return ok && episode_error.empty() ? 0 : 1;
}

namespace {
int run(const std::string& config_path, bool as_json) {
  return run_config(load_run_config(config_path), config_path, as_json, nullptr);
}
}  // namespace

void register_run(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto js = std::make_shared<bool>(false);
  auto* r = app.add_subcommand(
      "run",
      "run the host loop from a config file: backend sim (in-process MuJoCo), hil "
      "(firmware-sim with MuJoCo behind the servos) or dxl (Dynamixel arms)");
  r->add_option("--config", *config,
                "JSON config: backend, task, seed, ticks, period_ms, controller, cameras, record, "
                "realtime, arms (dxl), firmware_sim (hil), out; see tools/configs/")
      ->required();
  r->add_flag("--json", *js, "print the run report as JSON");
  r->callback([config, js] { run_subcommand("run", [&] { return run(*config, *js); }); });
}

}  // namespace avaloha::cli
