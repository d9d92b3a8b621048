// RunConfig from and to JSON: one strict reader (known keys only, types and ranges checked, every
// error naming the key), so no front end parses a run config of its own.
#include "app/run_config.hpp"
#include "hal/json_file.hpp"
#include "protocol/robot_description.hpp"

#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

namespace avaloha::app {

namespace {

using json = nlohmann::json;

// One JSON object of a config, with the keys it may have.
class Obj {
 public:
  Obj(const json& j, std::string where, std::set<std::string> known)
      : j_(j), where_(std::move(where)) {
    if (!j_.is_object()) throw ConfigError(where_ + " must be a JSON object");
    for (const auto& [k, _] : j_.items()) {
      if (known.count(k)) continue;
      std::string list;
      for (const auto& n : known)
        list += " " + n;
      throw ConfigError(where_ + ": unknown key '" + k + "'; known:" + list);
    }
  }
  bool has(const char* key) const { return j_.contains(key); }
  const json& at(const char* key) const { return j_.at(key); }
  std::string where(const char* key) const { return where_ + " " + key; }

  [[noreturn]] void wrong(const char* key, const std::string& what) const {
    throw ConfigError(where_ + ": '" + key + "' " + what + " (got " + j_.at(key).dump() + ")");
  }
  // A name among an enum's (enum_names), as its value.
  template <class E>
  E choice(const char* key, E fallback) const {
    if (!has(key)) return fallback;
    const std::string name = text(key, "");
    const auto v = parse_name<E>(name);
    if (!v) wrong(key, "must be " + name_list<E>());
    return *v;
  }
  std::string text(const char* key, std::string fallback) const {
    if (!has(key)) return fallback;
    if (!at(key).is_string()) wrong(key, "must be a string");
    return at(key).get<std::string>();
  }
  bool boolean(const char* key, bool fallback) const {
    if (!has(key)) return fallback;
    if (!at(key).is_boolean()) wrong(key, "must be true or false");
    return at(key).get<bool>();
  }
  double number(const char* key, double fallback, double lo, double hi) const {
    if (!has(key)) return fallback;
    return number_of(at(key), key, lo, hi);
  }
  std::optional<double> maybe_number(const char* key, double lo, double hi) const {
    if (!has(key)) return std::nullopt;
    return number_of(at(key), key, lo, hi);
  }
  std::int64_t integer(const char* key, std::int64_t fallback, std::int64_t lo,
                       std::int64_t hi) const {
    if (!has(key)) return fallback;
    return integer_of(at(key), key, lo, hi);
  }
  std::optional<int> maybe_int(const char* key, int lo, int hi) const {
    if (!has(key)) return std::nullopt;
    return static_cast<int>(integer_of(at(key), key, lo, hi));
  }
  double number_of(const json& v, const char* key, double lo, double hi) const {
    if (!v.is_number()) wrong(key, "must be a number");
    const double x = v.get<double>();
    if (!std::isfinite(x) || x < lo || x > hi) wrong(key, "must be a number in " + range(lo, hi));
    return x;
  }
  std::int64_t integer_of(const json& v, const char* key, std::int64_t lo, std::int64_t hi) const {
    // A whole number only: 3.7 ticks or a seed of -1 is a mistake to report, not to round.
    if (v.is_number_unsigned()) {  // every whole number >= 0 from a file is stored unsigned
      const auto u = v.get<std::uint64_t>();
      if (u > static_cast<std::uint64_t>(hi) || (lo > 0 && u < static_cast<std::uint64_t>(lo)))
        wrong(key, "must be a whole number in " + range(lo, hi));
      return static_cast<std::int64_t>(u);
    }
    if (v.is_number_integer()) {
      const auto i = v.get<std::int64_t>();
      if (i < lo || i > hi) wrong(key, "must be a whole number in " + range(lo, hi));
      return i;
    }
    if (v.is_number_float()) {
      const double x = v.get<double>();
      if (std::isfinite(x) && x == std::floor(x) && x >= static_cast<double>(lo) &&
          x <= static_cast<double>(hi))
        return static_cast<std::int64_t>(x);
    }
    wrong(key, "must be a whole number in " + range(lo, hi));
  }
  template <class T>
  static std::string range(T lo, T hi) {
    auto fmt = [](T x) {
      if constexpr (std::is_integral_v<T>) return std::to_string(x);
      std::string s = std::to_string(x);
      s.erase(s.find_last_not_of('0') + 1);
      if (!s.empty() && s.back() == '.') s.pop_back();
      return s;
    };
    return fmt(lo) + ".." + fmt(hi);
  }

 private:
  const json& j_;
  std::string where_;
};

constexpr std::int64_t kMaxTicks = 1'000'000'000;  // 463 days at 25 Hz

ControllerConfig controller_from(const json& j, const std::string& where) {
  const Obj o(j, where,
              {"type", "actions", "arm", "points", "ticks_per_point", "distance", "checkpoint",
               "wait_ms", "n_action_steps", "temporal_ensemble", "tail_s", "amplitude",
               "frequency_hz", "teleop", "shared", "dagger"});
  ControllerConfig c;
  if (o.has("teleop")) {
    const Obj t(o.at("teleop"), where + " teleop",
                {"trace", "inputs_from", "hands", "head", "head_clutch", "stale_ms", "stop_ms",
                 "head_catchup_rad_s", "head_catchup_m_s", "episode_s", "browser"});
    TeleopConfig& tc = c.teleop;
    tc.trace = t.text("trace", "");
    tc.inputs_from = t.text("inputs_from", "");
    tc.hands = t.choice("hands", tc.hands);
    tc.head = t.boolean("head", tc.head);
    tc.head_clutch = t.choice("head_clutch", tc.head_clutch);
    tc.stale_ms = t.number("stale_ms", tc.stale_ms, 1, 10'000);
    tc.stop_ms = t.number("stop_ms", tc.stop_ms, 1, 600'000);
    tc.episode_s = t.number("episode_s", tc.episode_s, 0, 86'400);
    tc.head_catchup_rad_s = t.number("head_catchup_rad_s", tc.head_catchup_rad_s, 0.01, 10);
    tc.head_catchup_m_s = t.number("head_catchup_m_s", tc.head_catchup_m_s, 0.001, 2);
    if (tc.stop_ms < tc.stale_ms)
      throw ConfigError(where +
                        " teleop: stop_ms must not be below stale_ms (hold first, then stop)");
    if (t.has("browser")) {
      const Obj b(t.at("browser"), where + " teleop browser",
                  {"listen", "port", "codec", "bitrate_kbps", "synthetic_width", "synthetic_height",
                   "fps", "cert_dir"});
      BrowserConfig bc;
      bc.listen = b.text("listen", bc.listen);
      bc.port = static_cast<int>(b.integer("port", bc.port, 0, 65535));
      bc.codec = b.text("codec", bc.codec);
      if (bc.codec != "h264" && bc.codec != "vp8") b.wrong("codec", "must be h264 or vp8");
      bc.bitrate_kbps = static_cast<int>(b.integer("bitrate_kbps", bc.bitrate_kbps, 100, 100'000));
      bc.synthetic_width = static_cast<int>(b.integer("synthetic_width", 0, 0, 3840));
      bc.synthetic_height = static_cast<int>(b.integer("synthetic_height", 0, 0, 2160));
      if ((bc.synthetic_width > 0) != (bc.synthetic_height > 0) || bc.synthetic_width % 2 ||
          bc.synthetic_height % 2)
        throw ConfigError(where +
                          " teleop browser: synthetic_width and synthetic_height go "
                          "together, both even (an eye's size in pixels)");
      bc.fps = static_cast<int>(b.integer("fps", bc.fps, 1, 120));
      bc.cert_dir = b.text("cert_dir", "");
      tc.browser = bc;
    }
  }
  if (o.has("type")) {
    const std::string type = o.text("type", "");
    const auto t = parse_name<ControllerType>(type);
    if (!t) throw ConfigError(where + ".type '" + type + "': use " + name_list<ControllerType>());
    c.type = *t;
  }
  c.actions = o.text("actions", "");
  c.arm = o.text("arm", c.arm);
  if (o.has("points")) {
    const json& p = o.at("points");
    if (!p.is_array()) o.wrong("points", "must be [[x, y, z], ...] in metres (world)");
    for (const json& pt : p) {
      if (!pt.is_array() || pt.size() != 3) o.wrong("points", "must be [[x, y, z], ...] in metres");
      std::array<double, 3> xyz{};
      for (std::size_t k = 0; k < 3; ++k)
        xyz[k] = o.number_of(pt[k], "points", -10, 10);
      c.points.push_back(xyz);
    }
  }
  c.ticks_per_point =
      static_cast<int>(o.integer("ticks_per_point", c.ticks_per_point, 1, 1'000'000));
  c.distance = o.number("distance", c.distance, 0.05, 2.0);
  c.tail_s = o.number("tail_s", c.tail_s, 0, 60);
  c.checkpoint = o.text("checkpoint", "");
  c.wait_ms = o.maybe_number("wait_ms", 0, 60'000);
  c.n_action_steps = static_cast<int>(o.integer("n_action_steps", 0, 0, 10'000));
  c.temporal_ensemble = o.maybe_number("temporal_ensemble", 0, 10);
  c.amplitude = o.number("amplitude", c.amplitude, 0, 1.0);
  c.frequency_hz = o.number("frequency_hz", c.frequency_hz, 0, 10);
  c.shared = o.boolean("shared", false);
  if (o.has("dagger")) {
    const Obj d(o.at("dagger"), where + " dagger", {"stall_s", "lost_s"});
    DaggerConfig dc;
    dc.stall_s = d.number("stall_s", dc.stall_s, 0.1, 600);
    dc.lost_s = d.number("lost_s", dc.lost_s, 0, 60);
    c.dagger = dc;
  }
  return c;
}

}  // namespace

RunConfig RunConfig::from_json(const json& j, const std::string& where) {
  const Obj o(j, where, {"backend",
                         "task",
                         "seed",
                         "two_arm",
                         "ticks",
                         "period_ms",
                         "controller",
                         "cameras",
                         "ik",
                         "max_step_rad",
                         "max_stale_ticks",
                         "watchdog_ticks",
                         "record",
                         "realtime",
                         "arms",
                         "firmware_sim",
                         "bus_margin_ms",
                         "bus_watchdog_ms",
                         "telemetry",
                         "out",
                         "speed_scale",
                         "parallel_buses"});
  RunConfig c;
  if (o.has("backend")) {
    const std::string backend = o.text("backend", "");
    const auto b = parse_name<BackendKind>(backend);
    if (!b)
      throw ConfigError(where + ": backend '" + backend + "': use " + name_list<BackendKind>());
    c.backend = *b;
  }
  c.task = o.text("task", c.task);
  c.seed =
      static_cast<std::uint64_t>(o.integer("seed", 0, 0, std::numeric_limits<std::int64_t>::max()));
  c.two_arm = o.boolean("two_arm", false);
  c.ticks = o.integer("ticks", 0, 0, kMaxTicks);
  c.period_ms = o.maybe_number("period_ms", 0.1, 1000);
  c.out = o.text("out", c.out);
  if (o.has("controller"))
    c.controller = controller_from(o.at("controller"), where + " controller");
  if (o.has("cameras")) {
    const Obj cams(o.at("cameras"), where + " cameras",
                   {"render", "width", "height", "gl", "devices"});
    c.cameras.render = cams.boolean("render", false);
    c.cameras.width = static_cast<int>(cams.integer("width", c.cameras.width, 16, 1280));
    c.cameras.height = static_cast<int>(cams.integer("height", c.cameras.height, 16, 960));
    c.cameras.gl = cams.choice("gl", GlChoice::kAuto);
    if (cams.has("devices")) {
      const json& d = cams.at("devices");
      if (!d.is_array())
        throw ConfigError(where +
                          ": cameras.devices must be a list of {name, device, width, height, "
                          "fps, stereo}");
      for (std::size_t i = 0; i < d.size(); ++i) {
        const std::string w = where + " cameras.devices[" + std::to_string(i) + "]";
        const Obj dev(d[i], w, {"name", "device", "width", "height", "fps", "stereo"});
        UvcDeviceConfig u;
        u.name = dev.text("name", "");
        u.device = dev.text("device", "");
        u.width = static_cast<int>(dev.integer("width", u.width, 16, 4096));
        u.height = static_cast<int>(dev.integer("height", u.height, 16, 4096));
        u.fps = dev.number("fps", u.fps, 1, 240);
        u.stereo = dev.boolean("stereo", false);
        if (u.name.empty() || u.device.empty()) throw ConfigError(w + ": needs name and device");
        c.cameras.devices.push_back(std::move(u));
      }
    }
  }
  if (o.has("ik")) {
    const Obj ik(o.at("ik"), where + " ik",
                 {"position_integral", "manipulator_dls", "forearm_roll_limit", "av_gain"});
    c.ik.position_integral = ik.number("position_integral", 0, 0, 10);
    c.ik.manipulator_dls = ik.boolean("manipulator_dls", false);
    c.ik.forearm_roll_limit = ik.number("forearm_roll_limit", 0, 0, 3.2);
    c.ik.av_gain = ik.maybe_number("av_gain", 0.01, 1.0);
  }
  c.max_step_rad = o.maybe_number("max_step_rad", 1e-6, 10);
  // Slower than the safety envelope, never faster: 1 is the envelope itself.
  c.speed_scale = o.number("speed_scale", 1.0, 0.01, 1.0);
  c.max_stale_ticks = o.maybe_int("max_stale_ticks", 0, 1'000'000);
  c.watchdog_ticks = o.maybe_int("watchdog_ticks", 0, 1'000'000);
  c.parallel_buses = o.boolean("parallel_buses", true);
  if (o.has("record")) {
    const Obj r(o.at("record"), where + " record",
                {"format", "episode", "compression", "queue_ticks", "all_qpos", "on_error",
                 "durable", "flush_s", "codec", "task_text", "keep_failed"});
    c.record.format = r.choice("format", RecordFormat::kHdf5);
    c.record.episode = r.text("episode", "");
    if (r.has("episode") && c.record.episode.empty())
      throw ConfigError(where + (c.record.format == RecordFormat::kHdf5
                                     ? " record: 'episode' must name a file, e.g. "
                                       "data/episode_{n}.hdf5"
                                     : " record: 'episode' must name the LeRobot dataset's "
                                       "folder, e.g. data/lerobot/peg_insertion"));
    c.record.codec = r.text("codec", "h264");
    if (c.record.codec != "h264" && c.record.codec != "av1")
      throw ConfigError(where + " record: 'codec' is \"" + c.record.codec +
                        "\"; it may be h264 or av1");
    c.record.task_text = r.text("task_text", "");
    c.record.keep_failed = r.boolean("keep_failed", true);
    c.record.compression = static_cast<int>(r.integer("compression", 1, 0, 9));
    // Each slot holds a tick with its camera frames: 256 is ~10 s of six 480x640 cameras.
    c.record.queue_ticks = static_cast<int>(r.integer("queue_ticks", 16, 1, 256));
    c.record.all_qpos = r.boolean("all_qpos", false);
    c.record.on_error = r.choice("on_error", OnRecordError::kStop);
    c.record.durable = r.boolean("durable", true);
    c.record.flush_s = r.number("flush_s", 0.25, 0.02, 1.0);
  }
  if (o.has("telemetry")) {
    const Obj t(o.at("telemetry"), where + " telemetry", {"url", "prefix", "log"});
    TelemetryConfig tc;
    tc.url = t.text("url", tc.url);
    tc.prefix = t.text("prefix", tc.prefix);
    tc.log = t.text("log", "");
    c.telemetry = tc;
  }
  if (o.has("realtime")) {
    const Obj r(o.at("realtime"), where + " realtime",
                {"mode", "fifo_priority", "lock_memory", "cpus"});
    c.realtime.mode = r.choice("mode", host::RealtimeMode::kOff);
    c.realtime.fifo_priority = static_cast<int>(r.integer("fifo_priority", 0, 0, 99));
    c.realtime.lock_memory = r.boolean("lock_memory", false);
    if (r.has("cpus")) {
      if (!r.at("cpus").is_array()) r.wrong("cpus", "must be a list of CPU numbers");
      for (const json& cpu : r.at("cpus"))
        c.realtime.cpus.push_back(static_cast<int>(r.integer_of(cpu, "cpus", 0, 4095)));
    }
  }
  if (o.has("arms")) {
    const json& a = o.at("arms");
    if (!a.is_array())
      throw ConfigError(where + ": \"arms\" must be a list of {\"name\", \"port\", ...}");
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string w = where + " arms[" + std::to_string(i) + "]";
      const Obj arm(a[i], w, {"name", "port", "bus", "calibration", "commanded"});
      DxlArmConfig d;
      d.name = arm.text("name", "");
      d.port = arm.text("port", "");
      if (d.name.empty() || d.port.empty()) throw ConfigError(w + ": needs \"name\" and \"port\"");
      // The bus the robot description gives the arm, else one named as the arm.
      const auto* described = protocol::find_arm(d.name);
      d.bus = arm.text("bus", described ? std::string(described->bus) : d.name);
      d.calibration = arm.text("calibration", "");
      // A leader is read only: the operator moves it, torque on would fight the hand.
      const bool leader = described && described->role == protocol::ArmRole::kLeader;
      d.commanded = arm.boolean("commanded", !leader);
      if (leader && d.commanded)
        throw ConfigError(w + ": " + d.name +
                          " is a leader arm, read only (torque stays off): drop \"commanded\": "
                          "true");
      c.arms.push_back(std::move(d));
    }
  }
  if (o.has("firmware_sim")) {
    const Obj f(o.at("firmware_sim"), where + " firmware_sim",
                {"executable", "faults", "lockstep_timeout_ms", "wire_timing", "physics"});
    c.firmware_sim.executable = f.text("executable", "");
    if (f.has("faults")) {
      const json& fl = f.at("faults");
      if (!fl.is_array()) f.wrong("faults", "must be a list of firmware-sim commands");
      for (const json& x : fl) {
        if (!x.is_string()) f.wrong("faults", "must be a list of strings");
        c.firmware_sim.faults.push_back(x.get<std::string>());
      }
    }
    c.firmware_sim.lockstep_timeout_ms =
        static_cast<int>(f.integer("lockstep_timeout_ms", 2000, 1, 600'000));
    c.firmware_sim.wire_timing = f.boolean("wire_timing", false);
    c.firmware_sim.physics = f.boolean("physics", true);
  }
  c.bus_margin_ms = o.maybe_number("bus_margin_ms", 0, 10'000);
  c.bus_watchdog_ms = o.maybe_int("bus_watchdog_ms", 0, 2540);
  c.validate(where);
  return c;
}

namespace {
using tp_hands = host::teleop::Hands;
using tp_clutch = host::teleop::HeadClutch;
constexpr EnumName<BackendKind> kBackendNames[] = {
    {BackendKind::kSim, "sim"}, {BackendKind::kHil, "hil"}, {BackendKind::kDxl, "dxl"}};
constexpr EnumName<ControllerType> kControllerNames[] = {
    {ControllerType::kHold, "hold"},      {ControllerType::kReplay, "replay"},
    {ControllerType::kLookAt, "look_at"}, {ControllerType::kScripted, "scripted"},
    {ControllerType::kWave, "wave"},      {ControllerType::kTeleop, "teleop"},
    {ControllerType::kAct, "act"}};
constexpr EnumName<OnRecordError> kOnErrorNames[] = {{OnRecordError::kStop, "stop"},
                                                     {OnRecordError::kContinue, "continue"}};
constexpr EnumName<RecordFormat> kRecordFormatNames[] = {{RecordFormat::kHdf5, "hdf5"},
                                                         {RecordFormat::kLeRobot, "lerobot"}};
constexpr EnumName<GlChoice> kGlNames[] = {
    {GlChoice::kAuto, "auto"}, {GlChoice::kEgl, "egl"}, {GlChoice::kOsmesa, "osmesa"}};
constexpr EnumName<tp_hands> kHandsNames[] = {{tp_hands::kControllers, "controllers"},
                                              {tp_hands::kLeaders, "leaders"},
                                              {tp_hands::kHold, "hold"}};
constexpr EnumName<tp_clutch> kClutchNames[] = {{tp_clutch::kAlways, "always"},
                                                {tp_clutch::kGrip, "grip"}};
constexpr EnumName<host::RealtimeMode> kRealtimeNames[] = {
    {host::RealtimeMode::kOff, "off"},
    {host::RealtimeMode::kIgnore, "ignore"},
    {host::RealtimeMode::kRequire, "require"}};
}  // namespace

std::span<const EnumName<BackendKind>> enum_names(BackendKind) noexcept {
  return kBackendNames;
}
std::span<const EnumName<ControllerType>> enum_names(ControllerType) noexcept {
  return kControllerNames;
}
std::span<const EnumName<OnRecordError>> enum_names(OnRecordError) noexcept {
  return kOnErrorNames;
}
std::span<const EnumName<RecordFormat>> enum_names(RecordFormat) noexcept {
  return kRecordFormatNames;
}
std::span<const EnumName<GlChoice>> enum_names(GlChoice) noexcept {
  return kGlNames;
}
std::span<const EnumName<host::teleop::Hands>> enum_names(host::teleop::Hands) noexcept {
  return kHandsNames;
}
std::span<const EnumName<host::teleop::HeadClutch>> enum_names(host::teleop::HeadClutch) noexcept {
  return kClutchNames;
}
std::span<const EnumName<host::RealtimeMode>> enum_names(host::RealtimeMode) noexcept {
  return kRealtimeNames;
}

void RunConfig::validate(const std::string& where) const {
  using C = ControllerType;
  const C t = controller.type;
  const bool sim = backend == BackendKind::kSim;
  if ((t == C::kHold || t == C::kAct || t == C::kWave) && ticks == 0)
    throw ConfigError(where + ": a" + std::string(t == C::kAct ? "n " : " ") +
                      std::string(name_of(t)) + " run needs ticks > 0");
  if (t == C::kReplay && controller.actions.empty() && controller.rows.empty())
    throw ConfigError(where + ": controller.actions: give a CSV of joint targets, one row a tick");
  if (t == C::kLookAt && controller.points.empty())
    throw ConfigError(where + ": controller.points: give [[x, y, z], ...] in metres (world)");
  if (t == C::kAct && controller.checkpoint.empty())
    throw ConfigError(where + ": controller.checkpoint: give a checkpoint's pretrained_model/");
  const bool operated = t == C::kTeleop || controller.shared;
  if (controller.shared && t == C::kTeleop)
    throw ConfigError(where +
                      ": controller.shared: the operator takes over from another controller (act, "
                      "scripted, replay...); a teleop run is the operator's already");
  if (controller.dagger && (t == C::kTeleop || controller.shared || !sim))
    throw ConfigError(where +
                      ": controller.dagger: the task's demonstrator takes over from the driving "
                      "controller in the in-process simulation: backend sim, a type other than "
                      "teleop, not shared");
  if (operated && !controller.teleop.trace.empty() && !controller.teleop.inputs_from.empty())
    throw ConfigError(where + ": controller.teleop: give a trace or inputs_from, not both");
  if (operated && controller.teleop.hands == host::teleop::Hands::kLeaders && sim)
    throw ConfigError(where +
                      ": controller.teleop.hands leaders: the sim backend has no leader arms; use "
                      "hil (firmware-sim plays them) or dxl, or hands \"controllers\"");
  if (t == C::kScripted && !sim)
    throw ConfigError(where +
                      ": controller.type scripted plans from the in-process world: use backend "
                      "sim");
  if (two_arm && !sim)
    throw ConfigError(where + ": two_arm is the simulation's 2-arm scene: use backend sim");
  if (sim && !cameras.devices.empty())
    throw ConfigError(where +
                      ": cameras.devices is for the hil and dxl backends; sim renders "
                      "(cameras.render)");
  if (!sim && cameras.render)
    throw ConfigError(where +
                      ": cameras.render is for the sim backend; hil and dxl take cameras.devices");
  if (backend == BackendKind::kDxl && arms.empty())
    throw ConfigError(where + ": the dxl backend needs \"arms\": [{\"name\": \"" +
                      std::string(protocol::arms()[0].name) + "\", \"port\": \"/dev/ttyDXL_" +
                      std::string(protocol::arms()[0].bus) + "\"}, ...]");
  if (backend != BackendKind::kDxl && !arms.empty())
    throw ConfigError(where + ": \"arms\" is for the dxl backend (sim and hil have all three)");
}

std::vector<std::vector<double>> read_number_rows(const std::string& path, std::size_t width,
                                                  bool non_finite) {
  try {
    hal::require_regular_file(path, "rows file", 4ull << 30);
  } catch (const hal::FileError& e) {
    throw ConfigError(e.what());
  }
  std::ifstream in(path);
  if (!in) throw ConfigError("cannot read " + path);
  std::vector<std::vector<double>> rows;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty() || line[0] == '#') continue;
    const std::string at = path + ":" + std::to_string(n);
    std::vector<double> row;
    std::stringstream cells(line);
    for (std::string cell; std::getline(cells, cell, ',');) {
      char* end = nullptr;
      const double v = std::strtod(cell.c_str(), &end);
      if (cell.empty() || end == cell.c_str() || *end != '\0' || (!non_finite && !std::isfinite(v)))
        throw ConfigError(at + ": '" + hal::printable(cell) + "' is not a finite number");
      row.push_back(v);
    }
    if (width > 0 && row.size() != width)
      throw ConfigError(at + ": " + std::to_string(row.size()) + " values, expected " +
                        std::to_string(width));
    rows.push_back(std::move(row));
  }
  return rows;
}

RunConfig RunConfig::load(const std::string& path) {
  json j;
  try {
    j = hal::read_json_file(path, "--config");
  } catch (const hal::JsonFileError& e) {  // missing, a folder, syntax, 1e400
    throw ConfigError(e.what());
  }
  return from_json(j, path);
}

json RunConfig::to_json() const {
  json j = {{"backend", name_of(backend)},
            {"task", task},
            {"seed", seed},
            {"ticks", ticks},
            {"out", out}};
  if (two_arm) j["two_arm"] = true;
  if (period_ms) j["period_ms"] = *period_ms;
  json ctl = {{"type", name_of(controller.type)}};
  using C = ControllerType;
  const auto& c = controller;
  if (c.type == C::kReplay) ctl["actions"] = c.actions;
  if (c.type == C::kLookAt) {
    ctl["arm"] = c.arm;
    ctl["points"] = c.points;
    ctl["ticks_per_point"] = c.ticks_per_point;
    ctl["distance"] = c.distance;
  }
  if (c.type == C::kScripted) ctl["tail_s"] = c.tail_s;
  if (c.type == C::kAct) {
    ctl["checkpoint"] = c.checkpoint;
    if (c.wait_ms) ctl["wait_ms"] = *c.wait_ms;
    if (c.n_action_steps) ctl["n_action_steps"] = c.n_action_steps;
    if (c.temporal_ensemble) ctl["temporal_ensemble"] = *c.temporal_ensemble;
  }
  if (c.type == C::kTeleop || c.shared) {
    const auto& t = c.teleop;
    json tj = {{"hands", name_of(t.hands)},
               {"head", t.head},
               {"head_clutch", name_of(t.head_clutch)},
               {"stale_ms", t.stale_ms},
               {"stop_ms", t.stop_ms},
               {"episode_s", t.episode_s},
               {"head_catchup_rad_s", t.head_catchup_rad_s},
               {"head_catchup_m_s", t.head_catchup_m_s}};
    if (!t.trace.empty()) tj["trace"] = t.trace;
    if (!t.inputs_from.empty()) tj["inputs_from"] = t.inputs_from;
    if (t.browser) {
      const auto& b = *t.browser;
      tj["browser"] = {{"listen", b.listen},
                       {"port", b.port},
                       {"codec", b.codec},
                       {"bitrate_kbps", b.bitrate_kbps},
                       {"synthetic_width", b.synthetic_width},
                       {"synthetic_height", b.synthetic_height},
                       {"fps", b.fps}};
      if (!b.cert_dir.empty()) tj["browser"]["cert_dir"] = b.cert_dir;
    }
    ctl["teleop"] = tj;
  }
  if (c.shared) ctl["shared"] = true;
  if (c.dagger) ctl["dagger"] = {{"stall_s", c.dagger->stall_s}, {"lost_s", c.dagger->lost_s}};
  if (c.type == C::kWave) {
    ctl["amplitude"] = c.amplitude;
    ctl["frequency_hz"] = c.frequency_hz;
  }
  j["controller"] = ctl;
  json cams = json::object();
  if (backend == BackendKind::kSim)
    cams = {{"render", cameras.render},
            {"width", cameras.width},
            {"height", cameras.height},
            {"gl", name_of(cameras.gl)}};
  if (!cameras.devices.empty()) {
    cams["devices"] = json::array();
    for (const auto& d : cameras.devices)
      cams["devices"].push_back({{"name", d.name},
                                 {"device", d.device},
                                 {"width", d.width},
                                 {"height", d.height},
                                 {"fps", d.fps},
                                 {"stereo", d.stereo}});
  }
  j["cameras"] = cams;
  j["ik"] = {{"position_integral", ik.position_integral},
             {"manipulator_dls", ik.manipulator_dls},
             {"forearm_roll_limit", ik.forearm_roll_limit}};
  if (ik.av_gain) j["ik"]["av_gain"] = *ik.av_gain;
  if (max_step_rad) j["max_step_rad"] = *max_step_rad;
  if (speed_scale != 1.0) j["speed_scale"] = speed_scale;
  if (max_stale_ticks) j["max_stale_ticks"] = *max_stale_ticks;
  if (watchdog_ticks) j["watchdog_ticks"] = *watchdog_ticks;
  if (!parallel_buses) j["parallel_buses"] = false;
  if (!record.episode.empty())
    j["record"] = {{"format", name_of(record.format)},
                   {"episode", record.episode},
                   {"codec", record.codec},
                   {"task_text", record.task_text},
                   {"keep_failed", record.keep_failed},
                   {"compression", record.compression},
                   {"queue_ticks", record.queue_ticks},
                   {"all_qpos", record.all_qpos},
                   {"on_error", name_of(record.on_error)},
                   {"durable", record.durable},
                   {"flush_s", record.flush_s}};
  if (telemetry)
    j["telemetry"] = {
        {"url", telemetry->url}, {"prefix", telemetry->prefix}, {"log", telemetry->log}};
  j["realtime"] = {{"mode", name_of(realtime.mode)},
                   {"fifo_priority", realtime.fifo_priority},
                   {"lock_memory", realtime.lock_memory},
                   {"cpus", realtime.cpus}};
  if (!arms.empty()) {
    j["arms"] = json::array();
    for (const auto& a : arms)
      j["arms"].push_back({{"name", a.name},
                           {"port", a.port},
                           {"bus", a.bus},
                           {"calibration", a.calibration},
                           {"commanded", a.commanded}});
  }
  if (backend == BackendKind::kHil)
    j["firmware_sim"] = {{"executable", firmware_sim.executable},
                         {"faults", firmware_sim.faults},
                         {"lockstep_timeout_ms", firmware_sim.lockstep_timeout_ms},
                         {"wire_timing", firmware_sim.wire_timing},
                         {"physics", firmware_sim.physics}};
  if (bus_margin_ms) j["bus_margin_ms"] = *bus_margin_ms;
  if (bus_watchdog_ms) j["bus_watchdog_ms"] = *bus_watchdog_ms;
  return j;
}

}  // namespace avaloha::app
