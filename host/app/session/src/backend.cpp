// Backends: the simulation in process, firmware-sim with MuJoCo behind its servos (hil), or the
// Dynamixel arms (dxl), each with its cameras and clock, from a run config.
#include "app/backend.hpp"

#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <utility>

#include "hal/dxl_arm.hpp"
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
  kind = o.kind;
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

namespace {
bool is_leader(std::string_view arm) {
  const auto* d = protocol::find_arm(arm);
  return d && d->role == protocol::ArmRole::kLeader;
}
}  // namespace

std::vector<hal::Arm*> Backend::recorded_arms() const {
  std::vector<hal::Arm*> out;
  for (hal::Arm* a : arms)
    if (!is_leader(a->name())) out.push_back(a);
  return out;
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
// the bus: the two followers are told apart only by their links.)
void check_identity(const hal::DxlArmConfig& c, const std::string& bus_name,
                    const std::string& calibration_file, const std::string& where) {
  const auto link = std::filesystem::path(c.bus.path).filename().string();
  if (link.rfind("ttyDXL_", 0) == 0 && link.substr(7) != bus_name &&
      protocol::find_arm(link.substr(7)) != nullptr)
    throw ConfigError(where + ": port " + c.bus.path + " is the bus of " + link.substr(7) +
                      ", not " + bus_name + " (arm " + c.name +
                      "); give this arm's port, or the \"bus\" it is on");
  // The default calibration is the description's own; a file says whom it was made for.
  if (calibration_file.empty()) return;
  const auto* described = protocol::find_arm(bus_name);
  const std::string& file = calibration_file;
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
                        "'; defaults: " + protocol::bus_names() + ")");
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
  return (cfg.controller.type == ControllerType::kTeleop || cfg.controller.shared) &&
         cfg.controller.teleop.hands == host::teleop::Hands::kLeaders;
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
  std::string_view why() const noexcept override { return sim_.why(); }

 private:
  hal::Clock& sim_;
  hal::MonotonicClock wall_;
  std::int64_t start_ns_ = -1;
};
}  // namespace

namespace {

// The simulation in process: its arms, rendered cameras and a clock that steps the world.
void add_sim(const RunConfig& cfg, const std::string& where, Backend& b) {
  sim::SimRobotOptions so;
  if (cfg.period_ms) so.period_s = *cfg.period_ms / 1e3;
  so.task = cfg.task;
  so.seed = cfg.seed;
  so.render = cfg.cameras.render;
  so.width = cfg.cameras.width;
  so.height = cfg.cameras.height;
  so.world.av_arm = !cfg.two_arm;
  so.world.model_dir = cfg.model_dir;
  so.gl = cfg.cameras.gl == GlChoice::kEgl      ? sim::GlBackend::kEgl
          : cfg.cameras.gl == GlChoice::kOsmesa ? sim::GlBackend::kOsmesa
                                                : sim::GlBackend::kAuto;
  try {
    b.sim = std::make_unique<sim::SimRobot>(so);
  } catch (const sim::PeriodError& e) {
    throw ConfigError(where + ": period_ms: " + e.what());
  }
  b.arms.assign(b.sim->arms().begin(), b.sim->arms().end());
  b.cameras.assign(b.sim->cameras().begin(), b.sim->cameras().end());
  b.clock = &b.sim->clock();
  if (cfg.wall_paced) {
    b.own_clock = std::make_unique<WallPacedClock>(*b.clock);
    b.clock = b.own_clock.get();
  }
  b.period_s = b.sim->control_period();
}

// firmware-sim with the simulated arms' buses (and the leaders' for teleop from leader arms),
// MuJoCo behind the servos in lockstep unless physics is off; a DxlArm on each bus's link.
void add_hil(const RunConfig& cfg, double margin_ms, const std::string& where, Backend& b) {
  const bool lockstep = cfg.firmware_sim.physics;
  // In lockstep each tick steps the loop's period of the world (firmware-sim checks it is whole
  // physics steps): the model's control period unless the config names another.
  constexpr double kLockstepPeriodMs = 40.0;
  const double period_ms = cfg.period_ms.value_or(lockstep ? kLockstepPeriodMs : 20.0);
  std::vector<protocol::ArmDescription> buses(protocol::simulated_arms().begin(),
                                              protocol::simulated_arms().end());
  if (needs_leaders(cfg))  // firmware-sim plays them too (moved by its `hand` / `play`)
    for (const auto& arm : protocol::arms())
      if (arm.role == protocol::ArmRole::kLeader) buses.push_back(arm);
  std::vector<std::string> args;
  for (const auto& arm : buses) {
    args.push_back("--bus");
    args.push_back(std::string(arm.bus) + "=" + std::string(arm.layout));
  }
  if (lockstep)
    for (const std::string& a :
         {std::string("--physics"), cfg.task, std::string("--physics-seed"),
          std::to_string(cfg.seed), std::string("--physics-period-ms"), json(period_ms).dump()})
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
    auto c =
        dxl_config(std::string(arm.name), bus, b.link_dir + "/ttyDXL_" + bus, "", margin_ms, where);
    c.commanded = arm.role != protocol::ArmRole::kLeader;  // leaders: read only, torque off
    // In lockstep the servos' time is not the simulation's: a slow render would trip it.
    c.bus_watchdog_ms = lockstep ? 0 : cfg.bus_watchdog_ms.value_or(c.bus_watchdog_ms);
    b.dxl_arms.push_back(std::make_unique<hal::DxlArm>(std::move(c)));
  }
  if (lockstep)
    b.own_clock = std::make_unique<hal::SteppedClock>();
  else
    b.own_clock = std::make_unique<hal::MonotonicClock>();
  b.period_s = period_ms / 1e3;
}

// The Dynamixel arms on their ports, each checked against its calibration and bus.
void add_dxl(const RunConfig& cfg, double margin_ms, const std::string& where, Backend& b) {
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

}  // namespace

Backend make_backend(const RunConfig& cfg, const std::string& where) {
  Backend b;
  b.kind = cfg.backend;
  if (b.kind == BackendKind::kSim) {
    add_sim(cfg, where, b);
    return b;
  }
  for (std::size_t i = 0; i < cfg.cameras.devices.size(); ++i) {
    if (!camera_opener())
      throw ConfigError(where + ": cameras.devices: this program has no camera backend");
    camera_opener()(cfg.cameras.devices[i], b,
                    where + " cameras.devices[" + std::to_string(i) + "]");
  }
  const bool hil = b.kind == BackendKind::kHil;
  const bool lockstep = hil && cfg.firmware_sim.physics;
  // In lockstep firmware-sim holds a read until its tick's world step, for up to its lockstep
  // timeout: a host that gave up sooner would go on with a stale state, and a run that should
  // repeat bit for bit would not (a busy machine's slow step is not a lost reply).
  const double margin_ms =
      cfg.bus_margin_ms.value_or(lockstep ? cfg.firmware_sim.lockstep_timeout_ms + 200.0
                                 : hil    ? 20.0
                                          : 2.0);
  if (hil)
    add_hil(cfg, margin_ms, where, b);
  else
    add_dxl(cfg, margin_ms, where, b);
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

}  // namespace avaloha::app
