// The guided bring-up of an arm on its bus (the 7-DoF AV arm by default): find
// the servos across baud rates and put a replacement in its place, configure modes and limits
// (the pan servo's new role), check the shadows, zero and direction calibration with torque off,
// a watched slow sweep of the wrist joints, a camera check, and the calibration file the host loop
// loads plus a report with plots. Every step shows its changes before it writes them and can run
// again; Ctrl-C is only honoured between writes and leaves the arm holding or limp.
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <optional>
#include <set>
#include <sstream>
#include <thread>

#include "app/bringup.hpp"
#include "app/run_config.hpp"
#include "hal/dxl_arm.hpp"
#include "hal/dxl_bus.hpp"
#include "hal/robot.hpp"
#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "protocol/arm_layout.hpp"
#include "protocol/control_table.hpp"
#include "protocol/units.hpp"

namespace avaloha::app {
namespace {

namespace fs = std::filesystem;
namespace p = avaloha::protocol;
using json = nlohmann::json;
using SteadyClock = std::chrono::steady_clock;

constexpr const char* kStepNames[] = {"discover", "configure", "zero", "directions",
                                      "sweep",    "camera",    "write"};

using StepFailed = BringupFault;
using NotApproved = BringupNotApproved;
using Options = BringupOptions;

// 0,1,2,3,7 -> "0-3,7".
std::string ranges(const std::vector<std::uint8_t>& ids) {
  std::string out;
  for (std::size_t i = 0; i < ids.size();) {
    std::size_t j = i;
    while (j + 1 < ids.size() && ids[j + 1] == ids[j] + 1)
      ++j;
    if (!out.empty()) out += ",";
    out += std::to_string(ids[i]) + (j > i ? "-" + std::to_string(ids[j]) : "");
    i = j + 1;
  }
  return out;
}

// The bus of the bring-up (the operator is told about a slow FTDI latency timer).
std::optional<hal::DxlBus> open_bus_for(const BringupBus& o, Operator& op) {
  auto bus = hal::DxlBus::open(
      hal::bus_config(o.port, o.baud, o.margin_ms, o.latency_ms, o.return_delay_us));
  if (!bus) throw StepFailed(bus.error().message);
  if (const auto w = hal::latency_timer_warning(*bus); !w.empty()) op.say(w);
  return std::move(bus.value());
}

// One register change, shown before it is written.
struct Change {
  std::uint8_t id = 0;
  std::string joint;
  const p::RegisterInfo* reg = nullptr;
  std::int64_t from = 0, to = 0;
  std::string why;
  std::string who;  // how to name the servo when it is not yet in its slot
};

struct Found {
  std::uint8_t id;
  std::uint32_t baud;
  std::uint16_t model;
  int return_delay = -1, torque = -1;
};

std::string num(double v, int precision = 0) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(precision) << v;
  return s.str();
}

std::string hex(int v) {
  std::ostringstream s;
  s << "0x" << std::hex << v;
  return s.str();
}

std::string hw_error_names(int bits) {
  std::string s;
  const std::pair<int, const char*> names[] = {{p::hw_error::kInputVoltage, "input voltage"},
                                               {p::hw_error::kOverheating, "overheating"},
                                               {p::hw_error::kMotorEncoder, "motor encoder"},
                                               {p::hw_error::kElectricalShock, "electrical shock"},
                                               {p::hw_error::kOverload, "overload"}};
  for (const auto& [bit, name] : names)
    if (bits & bit) s += (s.empty() ? "" : ", ") + std::string(name);
  return (s.empty() ? "unknown" : s) + " (" + hex(bits) + ")";
}

// Where each joint's positive direction is, as the URDF's axes put it (docs/BRINGUP.md).
std::string positive_hint(std::string_view joint) {
  if (joint == "waist") return "turn the arm left (counter-clockwise seen from above)";
  if (joint == "shoulder") return "lean the upper arm forward and down";
  if (joint == "elbow") return "lower the forearm";
  if (joint == "forearm_roll" || joint == "wrist_rotate" || joint == "wrist_2")
    return "roll clockwise, seen from behind the arm";
  if (joint == "wrist_angle" || joint == "wrist_1") return "tip the wrist down";
  if (joint == "wrist_3") return "pan the camera left (counter-clockwise seen from above)";
  if (joint == "gripper") return "open the gripper";
  return "the joint's positive direction";
}

// One servo of the bring-up as a one-joint hal::Arm, so that the sweep runs in host::Loop like
// every other motion: position in rad (0 at tick 2048), effort = Present Current in mA. A read
// fails the tick (kFault; failure() says which) on a lost link, a hardware alert or a temperature
// over the limit; deactivate() holds where it is with torque on, as the other joints do. It keeps
// every tick's sample (preallocated) and polls the operator's stop between ticks.
class SweepServoArm final : public hal::Arm {
 public:
  struct Sample {
    double t, goal_deg, position_deg, current_ma, temperature_c;
  };
  enum class Failure : std::uint8_t { kNone, kLink, kAlert, kHot };

  SweepServoArm(hal::DxlBus& bus, std::uint8_t id, std::int32_t lo, std::int32_t hi,
                double max_temperature_c, const hal::Clock& clock, const Operator& op,
                std::atomic<bool>& stop, std::size_t capacity)
      : bus_(bus),
        id_(id),
        lo_(lo),
        hi_(hi),
        max_temperature_c_(max_temperature_c),
        clock_(clock),
        op_(op),
        stop_(stop) {
    samples_.reserve(capacity);
  }
  std::string_view name() const noexcept override { return "sweep"; }
  int joint_count() const noexcept override { return 1; }
  std::string_view joint_name(int) const noexcept override { return "swept"; }
  void limits(int, double& lower, double& upper) const noexcept override {
    lower = p::position_to_rad(lo_);
    upper = p::position_to_rad(hi_);
  }
  bool configure() override { return true; }
  bool activate() override { return hold(); }
  bool deactivate() override { return hold(); }
  hal::ArmState state() const noexcept override { return hal::ArmState::kActive; }
  std::string_view why() const noexcept override { return "see failure()"; }

  hal::IoStatus read(hal::JointState& out) noexcept override {
    if (op_.stop_requested()) stop_.store(true);
    // Present Current (126, 2 bytes) .. Present Position (132, 4 bytes).
    const auto rd = retried([&] { return bus_.read(id_, p::reg::kPresentCurrent, 10); });
    if (!rd.link_ok() || rd.data.size() != 10) return fail(Failure::kLink, rd);
    if (rd.alert() || write_alert_) return fail(Failure::kAlert, rd);
    const auto current = p::get_le_signed(rd.data.subspan(0, 2));
    const auto position = p::get_le_signed(rd.data.subspan(6, 4));
    if (reads_++ % 10 == 0) {
      const auto t = retried([&] { return bus_.read(id_, p::reg::kPresentTemperature, 1); });
      if (!t.ok() || t.data.size() != 1) return fail(Failure::kLink, t);
      temperature_ = t.data[0];
    }
    if (t0_ < 0) t0_ = clock_.now_ns();
    out.count = 1;
    out.position[0] = p::position_to_rad(position);
    out.effort[0] = p::current_to_ma(current);
    out.stamp_ns = clock_.now_ns();
    out.status = hal::IoStatus::kOk;
    if (samples_.size() < samples_.capacity())
      samples_.push_back({static_cast<double>(out.stamp_ns - t0_) * 1e-9,
                          p::position_to_rad(goal_) * 180 / p::kPi,
                          p::position_to_rad(position) * 180 / p::kPi, out.effort[0],
                          static_cast<double>(temperature_)});
    if (temperature_ > max_temperature_c_) return fail(Failure::kHot, rd);
    return hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double> targets) noexcept override {
    goal_ = p::rad_to_position(targets[0]);
    const auto w = retried([&] { return bus_.write_value(id_, p::reg::kGoalPosition, 4, goal_); });
    if (!w.link_ok()) return fail(Failure::kLink, w);
    write_alert_ = w.alert();
    return hal::IoStatus::kOk;
  }

  Failure failure() const noexcept { return failure_; }
  // The reply that failed (its link status and id; no data).
  const hal::ServoReply& failed_reply() const noexcept { return failed_; }
  int temperature() const noexcept { return temperature_; }
  std::vector<Sample> take_samples() { return std::move(samples_); }

 private:
  // A lost or garbled reply is tried again (both transactions are idempotent); nothing else.
  template <class Op>
  hal::ServoReply retried(Op&& op) noexcept {
    hal::ServoReply r;
    for (int attempt = 0; attempt < 3; ++attempt) {
      r = op();
      if (r.link != hal::LinkStatus::kTimeout && r.link != hal::LinkStatus::kCorrupt) break;
    }
    return r;
  }
  hal::IoStatus fail(Failure f, const hal::ServoReply& r) noexcept {
    failure_ = f;
    failed_ = r;
    failed_.data = {};
    return hal::IoStatus::kFault;
  }
  bool hold() {
    const auto r = retried([&] { return bus_.read(id_, p::reg::kPresentPosition, 4); });
    if (!r.ok() || r.data.size() != 4) return false;
    goal_ = p::get_le_signed(r.data);
    return bus_.write_value(id_, p::reg::kGoalPosition, 4, goal_).ok();
  }

  hal::DxlBus& bus_;
  std::uint8_t id_;
  std::int32_t lo_, hi_, goal_ = p::kCenterTick;
  double max_temperature_c_;
  const hal::Clock& clock_;
  const Operator& op_;
  std::atomic<bool>& stop_;
  std::vector<Sample> samples_;
  std::int64_t t0_ = -1, reads_ = 0;
  int temperature_ = 0;
  bool write_alert_ = false;
  Failure failure_ = Failure::kNone;
  hal::ServoReply failed_;
};

class Bringup {
 public:
  Bringup(Options o, const p::ArmLayout& layout, Operator& op)
      : o_(std::move(o)), layout_(layout), op_(op) {
    interactive_ = !o_.non_interactive && op_.interactive();
    if (o_.hand_timeout_s < 0) o_.hand_timeout_s = interactive_ ? 60.0 : 0.0;
    fs::create_directories(o_.out);
    load_state();
  }

  void run_step(const std::string& step) {
    current_step_ = step;
    say("== " + step);
    if (step == "discover") discover();
    if (step == "configure") configure();
    if (step == "zero") zero();
    if (step == "directions") directions();
    if (step == "sweep") sweep();
    if (step == "camera") camera();
    if (step == "write") write_outputs();
    state_["steps"][step]["done"] = true;
    state_["bus_retries"] = retries_;
    save_state();
  }

  // The summary for --json and the end of the run.
  json summary() const { return state_; }
  void note_failure(const std::string& why) {
    state_["stopped"] = {{"step", current_step_}, {"why", why}};
    save_state();
  }

 private:
  // ---- output and questions ----
  void say(const std::string& line) const {
    if (!o_.quiet) op_.say(line);
  }

  bool ask(const std::string& question) {
    // Later steps plan from the bus as this step's writes leave it, so a dry run ends here: what
    // it showed is exactly what --yes writes at this step, and nothing more is known yet.
    if (o_.dry_run)
      throw NotApproved(
          "--dry-run: nothing written. The changes above are what --yes writes at "
          "step " +
          current_step_ + " (\"" + question +
          "\"); the steps after it are planned from the bus as these writes leave "
          "it, so run this step with --yes, then --dry-run the rest");
    if (o_.yes) {
      say("  " + question + " yes (--yes)");
      return true;
    }
    if (!interactive_)
      throw NotApproved(question + " Not approved: run again with --yes to do it.");
    if (op_.confirm(question)) return true;
    throw NotApproved(question + " You said no (or did not answer); nothing was written.");
  }

  void wait_for_operator(const std::string& what) {
    if (!interactive_) {
      say("  " + what + " (non-interactive: going on)");
      return;
    }
    op_.wait(what);
  }

  void check_stop() const {
    if (op_.stop_requested())
      throw StepFailed("stopped by Ctrl-C between two writes; every write so far completed");
  }

  // ---- bus helpers ----
  hal::DxlBus& bus() {
    if (!bus_) {
      auto b = open_bus_for(o_.bus, op_);
      bus_.emplace(std::move(*b));
      bus_->timing().return_delay = std::chrono::microseconds(508);  // unknown servos: factory RDT
    }
    return *bus_;
  }

  void at_baud(std::uint32_t baud) {
    if (bus().baud() == baud) return;
    if (bus().set_baud(baud) != hal::PortErrorKind::kNone)
      throw StepFailed(o_.bus.port + " refused " + std::to_string(baud) + " bps");
  }

  std::string label(std::uint8_t id) const {
    const auto* s = p::find_slot(layout_, id);
    return "ID " + std::to_string(id) + (s ? " (" + std::string(s->joint) + ")" : "");
  }

  [[noreturn]] void bus_failure(const hal::ServoReply& r, const std::string& doing) {
    if (r.link == hal::LinkStatus::kPortLost)
      throw StepFailed(o_.bus.port + " went away while " + doing +
                       " (USB unplugged or power lost); the servos keep their last goal. Plug it "
                       "back in and run this step again");
    throw StepFailed(label(r.id) + ": " + doing + ": " + describe_failure(r, bus().baud()));
  }

  // One servo transaction, tried again after a lost or garbled reply (both are idempotent here);
  // a lost port or a servo's refusal is final.
  template <class Op>
  hal::ServoReply with_retries(Op&& op) {
    hal::ServoReply r;
    for (int attempt = 0; attempt < 3; ++attempt) {
      r = op();
      if (r.link != hal::LinkStatus::kTimeout && r.link != hal::LinkStatus::kCorrupt) break;
      ++retries_;
    }
    return r;
  }
  hal::ServoReply read_reg(std::uint8_t id, std::uint16_t address, std::uint16_t size) {
    return with_retries([&] { return bus().read(id, address, size); });
  }
  hal::ServoReply write_reg(std::uint8_t id, std::uint16_t address, std::uint8_t size,
                            std::int32_t value) {
    return with_retries([&] { return bus().write_value(id, address, size, value); });
  }

  std::int64_t read_value(std::uint8_t id, std::uint16_t address, std::uint8_t size, bool is_signed,
                          const std::string& what) {
    const auto r = read_reg(id, address, size);
    if (!r.ok() || r.data.size() != size) bus_failure(r, "reading " + what);
    return is_signed ? std::int64_t{p::get_le_signed(r.data)} : std::int64_t{p::get_le(r.data)};
  }

  const p::ModelInfo& model_of(std::uint8_t id) const {
    const auto* s = p::find_slot(layout_, id);
    const auto* m = s ? p::find_model(s->model) : nullptr;
    if (!m) throw StepFailed(label(id) + ": no control table for its model");
    return *m;
  }

  Change change(std::uint8_t id, std::uint16_t address, std::int64_t from, std::int64_t to,
                std::string why) const {
    const auto ref = p::register_at(model_of(id), address);
    const auto* s = p::find_slot(layout_, id);
    return {id, s ? std::string(s->joint) : "", ref->info, from, to, std::move(why), {}};
  }

  void show(const std::vector<Change>& changes) const {
    for (const auto& c : changes) {
      say("  " + (c.who.empty() ? label(c.id) : c.who) + ": " + std::string(c.reg->name) + " " +
          std::to_string(c.from) + " -> " + std::to_string(c.to) +
          (c.why.empty() ? "" : "  (" + c.why + ")"));
    }
  }

  // Writes the changes in order, each read back; torque goes off first on servos whose EEPROM
  // changes (asked as part of the plan).
  void apply(std::vector<Change> changes, const std::string& question) {
    if (changes.empty()) {
      say("  nothing to change");
      return;
    }
    std::vector<Change> plan;
    std::set<std::uint8_t> torque_checked;
    for (const auto& c : changes) {
      if (c.reg->area == p::Area::kEeprom && torque_checked.insert(c.id).second) {
        if (read_value(c.id, p::reg::kTorqueEnable, 1, false, "torque_enable") != 0)
          plan.push_back(change(c.id, p::reg::kTorqueEnable, 1, 0, "EEPROM needs torque off"));
      }
      plan.push_back(c);
    }
    show(plan);
    ask(question);
    json& log = state_["written"];
    for (const auto& c : plan) {
      check_stop();
      const auto r = write_reg(c.id, c.reg->address, c.reg->size, static_cast<std::int32_t>(c.to));
      if (!r.ok()) bus_failure(r, "writing " + std::string(c.reg->name));
      const auto back =
          read_value(c.id, c.reg->address, c.reg->size, c.reg->is_signed, std::string(c.reg->name));
      if (back != c.to)
        throw StepFailed(label(c.id) + ": " + std::string(c.reg->name) + " reads " +
                         std::to_string(back) + " after writing " + std::to_string(c.to));
      log.push_back({{"step", current_step_},
                     {"id", c.id},
                     {"register", std::string(c.reg->name)},
                     {"from", c.from},
                     {"to", c.to}});
    }
    save_state();
  }

  // ---- state kept in OUT/bringup.json between runs; the calibration in OUT/calibration.json ----
  fs::path state_path() const { return fs::path(o_.out) / "bringup.json"; }
  fs::path calibration_path() const { return fs::path(o_.out) / "calibration.json"; }

  void load_state() {
    state_ = json::object();
    std::ifstream in(state_path());
    if (in) {
      try {
        in >> state_;
      } catch (const json::exception& e) {
        throw ConfigError(state_path().string() + " is not valid JSON (" + e.what() +
                          "); move it away to start the bring-up afresh");
      }
      if (state_.value("layout", std::string(layout_.name)) != layout_.name)
        throw ConfigError(state_path().string() + " is the bring-up of a " +
                          state_["layout"].get<std::string>() + " arm, not " +
                          std::string(layout_.name) + "; use another --out");
    }
    state_["layout"] = std::string(layout_.name);
    state_["port"] = o_.bus.port;
    if (!state_.contains("steps")) state_["steps"] = json::object();
    if (!state_.contains("written")) state_["written"] = json::array();
    calibration_.layout = std::string(layout_.name);
    // The arm it is for, where the port says (udev's /dev/ttyDXL_<bus>): the host checks it.
    if (const auto port = fs::path(o_.bus.port).filename().string(); port.rfind("ttyDXL_", 0) == 0)
      calibration_.arm = port.substr(7);
    if (fs::exists(calibration_path())) {
      try {
        calibration_ = hal::load_calibration(calibration_path().string());
      } catch (const std::runtime_error& e) {
        throw ConfigError(std::string(e.what()) + "; move it away to calibrate afresh");
      }
    }
  }

  void save_state() const {
    const auto tmp = state_path().string() + ".tmp";
    std::ofstream(tmp) << state_.dump(2) << "\n";
    fs::rename(tmp, state_path());
  }

  hal::JointCalibration& joint_cal(std::string_view joint) {
    for (auto& [name, jc] : calibration_.joints)
      if (name == joint) return jc;
    calibration_.joints.emplace_back(std::string(joint), hal::JointCalibration{});
    return calibration_.joints.back().second;
  }

  void save_calibration() {
    hal::JointMap check(calibration_);  // throws on anything the host loop would refuse
    (void)check;
    const auto tmp = calibration_path().string() + ".tmp";
    std::ofstream(tmp) << hal::calibration_json(calibration_) << "\n";
    fs::rename(tmp, calibration_path());
  }

  std::vector<const p::ServoSlot*> commanded() const {
    std::vector<const p::ServoSlot*> v;
    for (const auto& s : layout_.servos)
      if (s.commanded) v.push_back(&s);
    return v;
  }

  std::int32_t present_position(std::uint8_t id) {
    return static_cast<std::int32_t>(
        read_value(id, p::reg::kPresentPosition, 4, true, "present_position"));
  }

  void torque_off_all(const std::string& why) {
    std::vector<Change> c;
    for (const auto& s : layout_.servos)
      if (read_value(s.id, p::reg::kTorqueEnable, 1, false, "torque_enable") != 0)
        c.push_back(change(s.id, p::reg::kTorqueEnable, 1, 0, why));
    if (!c.empty()) apply(c, "Torque off: the arm goes limp. Hold it. Go on?");
  }

  // ---- step 1: find every servo across baud rates and put replacements in their place ----
  void discover() {
    const auto& ids = o_.ids;
    const auto& bauds = o_.bauds;
    const auto target_baud = *p::baud_from_register(layout_.baud_register);
    std::vector<Found> found;
    for (const auto baud : bauds) {
      at_baud(baud);
      say("  scanning IDs " + ranges(o_.ids) + " at " + std::to_string(baud) + " bps");
      for (const auto id : ids) {
        check_stop();
        const auto ping = bus().ping(id);
        if (ping.link == hal::LinkStatus::kPortLost) {
          hal::ServoReply r;
          r.id = id;
          r.link = ping.link;
          bus_failure(r, "scanning");
        }
        if (ping.link != hal::LinkStatus::kOk) continue;
        Found f{id, baud, ping.model};
        const auto rdt = read_reg(id, p::reg::kReturnDelayTime, 1);
        if (rdt.ok()) f.return_delay = rdt.data[0];
        const auto tq = read_reg(id, p::reg::kTorqueEnable, 1);
        if (tq.ok()) f.torque = tq.data[0];
        found.push_back(f);
      }
    }
    json listing = json::array();
    for (const auto& f : found) {
      const auto* m = p::find_model(f.model);
      listing.push_back({{"id", f.id},
                         {"baud", f.baud},
                         {"model", m ? std::string(m->name) : std::to_string(f.model)},
                         {"return_delay", f.return_delay}});
      say("  found ID " + std::to_string(f.id) + " at " + std::to_string(f.baud) +
          " bps: " + (m ? std::string(m->name) : "model " + std::to_string(f.model)));
    }
    state_["steps"]["discover"]["found"] = listing;

    // Which slots answer where they belong, which servos are elsewhere, and where each goes.
    std::vector<const p::ServoSlot*> missing;
    std::vector<Found> strangers;
    for (const auto& s : layout_.servos) {
      const auto it = std::find_if(found.begin(), found.end(), [&](const Found& f) {
        return f.id == s.id && f.baud == target_baud;
      });
      if (it == found.end()) {
        missing.push_back(&s);
      } else if (it->model != s.model) {
        throw StepFailed(label(s.id) + " is a " + p::find_model(it->model)->name.data() +
                         " where the layout has a " + std::string(p::find_model(s.model)->name) +
                         ": the wrong servo is fitted (or two arms share the bus)");
      }
    }
    for (const auto& f : found) {
      const bool placed = f.baud == target_baud && p::find_slot(layout_, f.id) != nullptr;
      if (!placed) strangers.push_back(f);
    }
    std::map<std::string, int> assigned;  // "ID@BAUD" -> new ID
    for (const auto& a : o_.assign) {
      const auto at = a.find('@'), eq = a.find('=');
      if (at == std::string::npos || eq == std::string::npos || eq < at)
        throw ConfigError("--assign '" + a + "': use OLD_ID@BAUD=NEW_ID, e.g. 1@57600=8");
      assigned[a.substr(0, eq)] = std::stoi(a.substr(eq + 1));
    }
    struct Move {
      Found from;
      const p::ServoSlot* to;
    };
    std::vector<Move> moves;
    for (const auto& f : strangers) {
      const std::string key = std::to_string(f.id) + "@" + std::to_string(f.baud);
      const p::ServoSlot* to = nullptr;
      if (assigned.count(key)) {
        for (const auto* s : missing)
          if (s->id == assigned[key]) to = s;
        if (!to)
          throw ConfigError("--assign " + key + "=" + std::to_string(assigned[key]) +
                            ": that ID is not a missing servo of the " + std::string(layout_.name) +
                            " layout");
      } else {
        std::vector<const p::ServoSlot*> fits;
        for (const auto* s : missing)
          if (s->model == f.model) fits.push_back(s);
        if (fits.size() > 1) {
          std::string ids_list;
          for (const auto* s : fits)
            ids_list += " " + std::to_string(s->id);
          throw StepFailed("the servo at ID " + key + " could be any of IDs" + ids_list +
                           " (same model); say which with --assign " + key + "=ID");
        }
        if (fits.empty()) {
          say("  warning: ID " + key + " fits no missing servo of the layout; left alone");
          continue;
        }
        to = fits.front();
      }
      missing.erase(std::find(missing.begin(), missing.end(), to));
      moves.push_back({f, to});
    }
    if (!missing.empty()) {
      std::string list;
      for (const auto* s : missing)
        list += (list.empty() ? "" : ", ") + label(s->id) + " " +
                std::string(p::find_model(s->model)->name);
      throw StepFailed("missing: " + list +
                       " answer at no baud rate tried. Check the cable to it and its power (12 V); "
                       "a replacement servo comes at ID 1, 57600 bps. Nothing was written");
    }
    json moved = json::array();
    for (const auto& m : moves) {
      // At the servo's own baud: Return Delay Time, then ID; then the baud rate at its new ID.
      at_baud(m.from.baud);
      if (bus().ping(m.to->id).link == hal::LinkStatus::kOk)
        throw StepFailed("ID " + std::to_string(m.to->id) + " is taken at " +
                         std::to_string(m.from.baud) + " bps too; move that servo first");
      say("  ID " + std::to_string(m.from.id) + " at " + std::to_string(m.from.baud) +
          " bps goes to " + label(m.to->id) + " at " + std::to_string(target_baud) + " bps");
      const int old_baud_reg = *p::register_from_baud(m.from.baud);
      std::vector<Change> plan;
      if (m.from.torque > 0)
        plan.push_back(change(m.to->id, p::reg::kTorqueEnable, 1, 0, "EEPROM needs torque off"));
      if (m.from.return_delay != layout_.return_delay)
        plan.push_back(change(m.to->id, p::reg::kReturnDelayTime, m.from.return_delay,
                              layout_.return_delay, "each reply waits 2 us per unit"));
      plan.push_back(change(m.to->id, p::reg::kId, m.from.id, m.to->id, "its place in the layout"));
      plan.push_back(change(m.to->id, p::reg::kBaudRate, old_baud_reg, layout_.baud_register,
                            "the bus speed of the arm"));
      for (auto& x : plan) {
        x.id = m.from.id;  // written as the servo is now
        x.who = "ID " + std::to_string(m.from.id) + " at " + std::to_string(m.from.baud) + " bps";
      }
      show(plan);
      ask("Move this servo to its place?");
      // Torque and Return Delay Time at the old ID (each read back), then the ID, then the baud.
      for (const auto& x : plan) {
        if (x.reg->address == p::reg::kId) break;
        check_stop();
        const auto r =
            write_reg(m.from.id, x.reg->address, x.reg->size, static_cast<std::int32_t>(x.to));
        if (!r.ok()) bus_failure(r, "writing " + std::string(x.reg->name));
        if (read_value(m.from.id, x.reg->address, x.reg->size, false, std::string(x.reg->name)) !=
            x.to)
          throw StepFailed("ID " + std::to_string(m.from.id) + ": " + std::string(x.reg->name) +
                           " did not take the new value");
      }
      check_stop();
      const auto rid = write_reg(m.from.id, p::reg::kId, 1, m.to->id);
      if (!rid.link_ok()) bus_failure(rid, "writing its new ID");
      if (bus().ping(m.to->id).link != hal::LinkStatus::kOk)
        throw StepFailed("the servo did not answer at its new ID " + std::to_string(m.to->id));
      check_stop();
      const auto rb = write_reg(m.to->id, p::reg::kBaudRate, 1, layout_.baud_register);
      if (rb.link == hal::LinkStatus::kPortLost) bus_failure(rb, "writing its baud rate");
      at_baud(target_baud);
      const auto ping = bus().ping(m.to->id);
      if (ping.link != hal::LinkStatus::kOk || ping.model != m.to->model)
        throw StepFailed(label(m.to->id) + " does not answer at " + std::to_string(target_baud) +
                         " bps after the change; run the discover step again");
      state_["written"].push_back(
          {{"step", "discover"},
           {"id", m.to->id},
           {"register", "id+baud_rate"},
           {"from", std::to_string(m.from.id) + "@" + std::to_string(m.from.baud)},
           {"to", std::to_string(m.to->id) + "@" + std::to_string(target_baud)}});
      moved.push_back({{"from_id", m.from.id},
                       {"from_baud", m.from.baud},
                       {"to_id", m.to->id},
                       {"joint", std::string(m.to->joint)}});
    }
    at_baud(target_baud);
    state_["steps"]["discover"]["moved"] = moved;
    say("  all " + std::to_string(layout_.servos.size()) + " servos of the " +
        std::string(layout_.name) + " layout answer at " + std::to_string(target_baud) + " bps");
  }

  // ---- step 2: modes, limits, the pan servo's new role, the shadows ----
  void configure() {
    const auto target_baud = *p::baud_from_register(layout_.baud_register);
    at_baud(target_baud);
    // Everything is read and checked before anything is written.
    for (const auto& s : layout_.servos) {
      const auto ping = bus().ping(s.id);
      if (ping.link != hal::LinkStatus::kOk) {
        hal::ServoReply r;
        r.id = s.id;
        r.link = ping.link;
        bus_failure(r, "pinging (run the discover step first)");
      }
      const auto hw = read_value(s.id, p::reg::kHardwareErrorStatus, 1, false, "hardware_error");
      if (hw != 0)
        throw StepFailed(label(s.id) + " reports a hardware error: " + hw_error_names(int(hw)) +
                         ". Find the cause (a blocked joint, the supply), then clear it with "
                         "avaloha dxl reboot --port " +
                         o_.bus.port + " --id " + std::to_string(s.id) + ". Nothing was written");
    }
    std::vector<Change> c;
    const bool av = layout_.name == "av7";
    for (const auto& s : layout_.servos) {
      const auto& m = model_of(s.id);
      auto want = [&](std::uint16_t address, std::int64_t value, const std::string& why) {
        const auto ref = p::register_at(m, address);
        const auto now = read_value(s.id, address, ref->info->size, ref->info->is_signed,
                                    std::string(ref->info->name));
        if (now != value) c.push_back(change(s.id, address, now, value, why));
      };
      const bool pan = av && s.joint == "wrist_3";
      want(p::reg::kReturnDelayTime, layout_.return_delay, "no reply delay");
      want(p::reg::kOperatingMode, 3,
           pan ? "position mode: the pan joint, no longer a gripper" : "position mode");
      want(p::reg::kDriveMode, s.drive_mode,
           pan ? "normal direction, velocity-based profile" : "direction of the layout");
      want(p::reg::kSecondaryId, s.secondary_id,
           s.secondary_id == 255 ? "not a shadow"
                                 : "shadow of ID " + std::to_string(s.secondary_id));
      want(p::reg::kVelocityLimit, layout_.velocity_limit, "");
      std::int32_t lo = s.min_position, hi = s.max_position;
      for (const auto& [name, jc] : calibration_.joints) {
        if (name != s.joint) continue;
        lo = jc.min_position.value_or(lo);
        hi = jc.max_position.value_or(hi);
      }
      want(p::reg::kMinPositionLimit, lo, lo != s.min_position ? "narrowed by the sweep" : "");
      want(p::reg::kMaxPositionLimit, hi, hi != s.max_position ? "narrowed by the sweep" : "");
      if (pan && m.has_current_sensing) {
        const auto ref = p::register_at(m, p::reg::kCurrentLimit);
        want(p::reg::kCurrentLimit, ref->info->default_value,
             "the factory limit; a gripper's low limit would stall the pan");
      }
    }
    apply(c, "Write these " + std::to_string(c.size()) + " changes?");
    state_["steps"]["configure"]["changes"] = c.size();
    check_shadows();
  }

  void check_shadows() {
    json shadows = json::array();
    for (const auto& s : layout_.servos) {
      if (s.secondary_id == 255) continue;
      const auto shadow = present_position(s.id);
      const auto master = present_position(s.secondary_id);
      const auto offset = read_value(s.id, p::reg::kHomingOffset, 4, true, "homing_offset");
      const auto gap = master - shadow;
      shadows.push_back({{"shadow", s.id},
                         {"master", s.secondary_id},
                         {"gap_ticks", gap},
                         {"homing_offset", offset}});
      say("  " + label(s.id) + " sits " + std::to_string(gap) + " ticks from its master " +
          label(s.secondary_id));
      if (std::abs(gap) <= o_.shadow_tolerance_ticks) continue;
      // Present Position = actual + Homing Offset in either direction (facts 2.7).
      const auto fixed = offset + gap;
      if (std::abs(fixed) > 1024)
        throw StepFailed(label(s.id) + " is " + std::to_string(gap) +
                         " ticks from its master: more than a Homing Offset can take up (1024). "
                         "Re-seat the horn of one of the pair");
      apply({change(s.id, p::reg::kHomingOffset, offset, fixed,
                    "aligns the shadow with its master; otherwise the pair fight")},
            "Align the shadow?");
    }
    state_["steps"]["configure"]["shadows"] = shadows;
  }

  // ---- step 3: zero with torque off at the reference pose ----
  void zero() {
    torque_off_all("zeroing is done by hand");
    wait_for_operator(
        "Hold the arm at the reference pose: every joint at 0 (arm stretched forward, level, the "
        "camera looking straight ahead).");
    json zeros = json::object();
    const double max_rad = o_.max_offset_deg * p::kPi / 180.0;
    std::vector<std::pair<std::string, double>> offsets;
    for (const auto* s : commanded()) {
      const auto ticks = present_position(s->id);
      const double angle = p::position_to_rad(ticks);
      if (std::fabs(angle) > max_rad)
        throw StepFailed(std::string(s->joint) + " reads " + num(angle * 180 / p::kPi, 1) +
                         " deg from its zero, more than --max-offset-deg " +
                         num(o_.max_offset_deg) +
                         ": is the arm at the reference pose? (nothing was written)");
      const auto& jc = joint_cal(s->joint);
      offsets.emplace_back(std::string(s->joint), -jc.direction * angle);
      zeros[std::string(s->joint)] = ticks;
    }
    for (const auto& [name, off] : offsets) {
      char line[160];
      std::snprintf(line, sizeof line, "  %s: offset %+.4f -> %+.4f rad", name.c_str(),
                    joint_cal(name).offset, off);
      say(line);
    }
    ask("Write these offsets to " + calibration_path().string() + "?");
    for (const auto& [name, off] : offsets)
      joint_cal(name).offset = off;
    save_calibration();
    state_["zero_ticks"] = zeros;
  }

  // ---- step 4: which way each joint turns, moved by hand ----
  void directions() {
    if (!state_.contains("zero_ticks"))
      throw StepFailed("run the zero step first: directions are measured from the zero pose");
    torque_off_all("directions are checked by hand");
    const double threshold = o_.hand_threshold_deg * p::kPi / 180.0;
    json result = json::object();
    std::vector<std::pair<std::string, int>> found;
    for (const auto* s : commanded()) {
      const std::string joint(s->joint);
      const auto zero_ticks = state_["zero_ticks"].value(joint, p::kCenterTick);
      if (interactive_)
        op_.say("  move " + joint + " by hand: " + positive_hint(joint) + ", at least " +
                num(o_.hand_threshold_deg) + " deg ...");
      const auto until = SteadyClock::now() +
                         std::chrono::milliseconds(static_cast<long>(o_.hand_timeout_s * 1000));
      double moved = 0.0;
      for (;;) {
        check_stop();
        moved = p::position_to_rad(present_position(s->id)) - p::position_to_rad(zero_ticks);
        if (std::fabs(moved) >= threshold || SteadyClock::now() >= until) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      if (std::fabs(moved) < threshold) {
        say("  " + joint + ": not moved, direction not checked");
        result[joint] = {{"checked", false}};
        continue;
      }
      const int dir = moved > 0 ? 1 : -1;
      result[joint] = {{"checked", true}, {"moved_rad", moved}, {"direction", dir}};
      found.emplace_back(joint, dir);
      say("  " + joint + ": moved " + num(moved, 3) + " rad, direction " + std::to_string(dir) +
          (dir != joint_cal(joint).direction ? " (changes)" : ""));
    }
    state_["steps"]["directions"]["joints"] = result;
    ask("Write these directions (and the offsets that follow from them) to " +
        calibration_path().string() + "?");
    for (const auto& [joint, dir] : found) {
      auto& jc = joint_cal(joint);
      const double zero_angle =
          p::position_to_rad(state_["zero_ticks"].value(joint, p::kCenterTick));
      jc.direction = dir;
      jc.offset = -dir * zero_angle;
    }
    save_calibration();
  }

  // ---- step 5: slow sweeps of the wrist with torque on, watching current ----
  using Sample = SweepServoArm::Sample;
  struct SweepResult {
    std::string joint;
    std::uint8_t id;
    std::vector<Sample> samples;
    std::int32_t lo_before, hi_before, lo_after, hi_after;
    std::vector<std::string> events;
  };

  std::vector<std::string> sweep_joints() const {
    std::vector<std::string> joints;
    if (!o_.sweep_joints.empty()) {
      std::stringstream in(o_.sweep_joints);
      for (std::string j; std::getline(in, j, ',');)
        joints.push_back(j);
    } else {
      for (const auto* s : commanded())
        if (s->joint.rfind("wrist", 0) == 0) joints.push_back(std::string(s->joint));
    }
    for (const auto& j : joints) {
      const auto all = commanded();
      if (std::none_of(all.begin(), all.end(), [&](const auto* s) { return s->joint == j; }))
        throw ConfigError("--sweep-joints: no joint '" + j + "' in the " +
                          std::string(layout_.name) + " layout");
    }
    return joints;
  }

  void hold_all() {
    for (const auto& s : layout_.servos) {
      if (!s.commanded) continue;
      const auto now = present_position(s.id);
      const auto r = write_reg(s.id, p::reg::kGoalPosition, 4, now);
      if (!r.ok()) bus_failure(r, "setting the goal to where it is");
    }
    for (const auto& s : layout_.servos) {
      const auto r = write_reg(s.id, p::reg::kTorqueEnable, 1, 1);
      if (!r.ok()) bus_failure(r, "turning torque on");
    }
  }

  void sweep() {
    const auto joints = sweep_joints();
    for (const auto& s : layout_.servos) {
      const auto hw = read_value(s.id, p::reg::kHardwareErrorStatus, 1, false, "hardware_error");
      if (hw != 0)
        throw StepFailed(label(s.id) + " reports a hardware error: " + hw_error_names(int(hw)) +
                         "; clear it (avaloha dxl reboot) before sweeping");
    }
    std::string list;
    for (const auto& j : joints)
      list += (list.empty() ? "" : ", ") + j;
    say("  torque on (every joint holds where it is), then " + list + " turn slowly at " +
        num(o_.sweep_speed_deg_s) + " deg/s; a current above " + num(o_.spike_ma) +
        " mA stops the sweep there");
    ask("The arm will move. Keep clear of it. Start the sweep?");
    hold_all();
    std::vector<SweepResult> results;
    for (const auto& j : joints)
      results.push_back(sweep_joint(j));
    // Narrow the limits where the sweep met resistance: servo EEPROM and the calibration file.
    std::vector<Change> c;
    for (const auto& r : results) {
      if (r.lo_after != r.lo_before)
        c.push_back(change(r.id, p::reg::kMinPositionLimit, r.lo_before, r.lo_after,
                           "the sweep met resistance"));
      if (r.hi_after != r.hi_before)
        c.push_back(change(r.id, p::reg::kMaxPositionLimit, r.hi_before, r.hi_after,
                           "the sweep met resistance"));
    }
    json out = json::array();
    for (const auto& r : results) {
      const auto plot = (fs::path(o_.out) / ("sweep_" + r.joint + ".png")).string();
      plot_sweep(r, plot);
      json samples = json::array();
      for (const auto& s : r.samples)
        samples.push_back({s.t, s.goal_deg, s.position_deg, s.current_ma, s.temperature_c});
      double peak = 0;
      for (const auto& s : r.samples)
        peak = std::max(peak, std::fabs(s.current_ma));
      out.push_back(
          {{"joint", r.joint},
           {"id", r.id},
           {"limits_before", {r.lo_before, r.hi_before}},
           {"limits_after", {r.lo_after, r.hi_after}},
           {"peak_current_ma", peak},
           {"events", r.events},
           {"plot", plot},
           {"samples_columns", {"t_s", "goal_deg", "position_deg", "current_ma", "temp_c"}},
           {"samples", samples}});
    }
    state_["steps"]["sweep"]["joints"] = out;
    save_state();
    if (!c.empty()) {
      // EEPROM needs torque off on the servo: that one joint goes limp for the write.
      apply(c, "Narrow these limits (that joint goes limp for the write, then holds again)?");
      for (const auto& r : results) {
        auto& jc = joint_cal(r.joint);
        const auto* slot = p::find_slot(layout_, r.id);
        jc.min_position =
            r.lo_after != slot->min_position ? std::optional(r.lo_after) : std::nullopt;
        jc.max_position =
            r.hi_after != slot->max_position ? std::optional(r.hi_after) : std::nullopt;
      }
      save_calibration();
      hold_all();
    }
    say("  the arm holds its pose with torque on (the zero step turns it off)");
  }

  // One joint swept by host::SweepController in host::Loop over that servo (SweepServoArm), on
  // the monotonic clock at --sweep-rate-hz; the limits narrow where it met resistance.
  SweepResult sweep_joint(const std::string& joint) {
    const p::ServoSlot* slot = nullptr;
    for (const auto* s : commanded())
      if (s->joint == joint) slot = s;
    SweepResult r{joint, slot->id, {}, 0, 0, 0, 0, {}};
    r.lo_before = r.lo_after = static_cast<std::int32_t>(
        read_value(slot->id, p::reg::kMinPositionLimit, 4, false, "min_position_limit"));
    r.hi_before = r.hi_after = static_cast<std::int32_t>(
        read_value(slot->id, p::reg::kMaxPositionLimit, 4, false, "max_position_limit"));
    const double ticks_per_deg = 4096.0 / 360.0;
    const auto margin = static_cast<std::int32_t>(std::lround(o_.margin_deg * ticks_per_deg));
    const std::int32_t zero = state_.contains("zero_ticks")
                                  ? state_["zero_ticks"].value(joint, p::kCenterTick)
                                  : p::kCenterTick;
    const auto range = static_cast<std::int32_t>(std::lround(o_.sweep_range_deg * ticks_per_deg));
    const std::int32_t lo = std::max(r.lo_before + 2, zero - range);
    const std::int32_t hi = std::min(r.hi_before - 2, zero + range);
    say("  " + label(slot->id) + ": sweep " + std::to_string(lo) + " .. " + std::to_string(hi) +
        " ticks from " + std::to_string(present_position(slot->id)));
    host::SweepParams sp;
    sp.lower = p::position_to_rad(lo);
    sp.upper = p::position_to_rad(hi);
    sp.step = o_.sweep_speed_deg_s * p::kPi / 180.0 / o_.sweep_rate_hz;
    sp.spike = o_.spike_ma;
    sp.back_off = 2 * margin * p::kRadPerTick;
    sp.reach = 8 * p::kRadPerTick;
    sp.settle_ticks = static_cast<int>(o_.sweep_rate_hz / 4);
    sp.stall_ticks = static_cast<int>(2 * o_.sweep_rate_hz);  // 2 s short of the goal: blocked
    host::SweepController sweep(sp);
    // Down, up and back over the range, each with a settle or a stall: a bound, not a schedule.
    const auto ticks = static_cast<std::int64_t>(3 * (sp.upper - sp.lower) / sp.step) +
                       3 * (sp.settle_ticks + sp.stall_ticks) + 100;
    hal::MonotonicClock clock;
    std::atomic<bool> stop{false};
    SweepServoArm arm(bus(), slot->id, r.lo_before, r.hi_before, o_.max_temperature_c, clock, op_,
                      stop, static_cast<std::size_t>(ticks));
    hal::Arm* arms[] = {&arm};
    host::LoopConfig lc;
    lc.period_ns = static_cast<std::int64_t>(1e9 / o_.sweep_rate_hz);
    lc.max_ticks = ticks;
    lc.max_step = 2 * sp.step;
    host::Loop loop(lc, arms, {}, clock, sweep);
    const auto stopped = loop.run(&stop);
    r.samples = arm.take_samples();
    switch (stopped) {
      case host::StopReason::kControllerFinished:
        break;
      case host::StopReason::kStopRequested:
        throw StepFailed("stopped by Ctrl-C during the sweep: " + label(slot->id) +
                         " holds where it was, torque on; every write completed");
      case host::StopReason::kArmFault:
        sweep_failure(arm, slot->id);
      default:
        throw StepFailed(label(slot->id) + ": the sweep did not finish (" +
                         host::stop_reason_name(stopped) + "): " + loop.why());
    }
    for (const bool down : {true, false}) {
      const auto stop_at = down ? sweep.low_stop() : sweep.high_stop();
      if (!stop_at) continue;
      const auto at = p::rad_to_position(*stop_at);
      auto& limit = down ? r.lo_after : r.hi_after;
      limit = down ? std::min(r.hi_before - 1, at + margin) : std::max(r.lo_after + 1, at - margin);
      r.events.push_back("current above " + num(o_.spike_ma) + " mA at " + std::to_string(at) +
                         " ticks going " + (down ? "down: min" : "up: max") + " limit -> " +
                         std::to_string(limit));
      say("  " + r.events.back());
    }
    if (r.events.empty()) say("  " + joint + ": no resistance over the range");
    return r;
  }

  [[noreturn]] void sweep_failure(const SweepServoArm& arm, std::uint8_t id) {
    switch (arm.failure()) {
      case SweepServoArm::Failure::kAlert: {
        const auto hw = read_value(id, p::reg::kHardwareErrorStatus, 1, false, "hardware_error");
        throw StepFailed(label(id) + " flagged a hardware error during the sweep: " +
                         hw_error_names(static_cast<int>(hw)) +
                         "; it turned its own torque off, the other joints hold");
      }
      case SweepServoArm::Failure::kHot:
        throw StepFailed(label(id) + " reached " + std::to_string(arm.temperature()) +
                         " C (limit --max-temperature-c " + num(o_.max_temperature_c) +
                         "); it holds where it is. Let it cool, then sweep again");
      default:
        bus_failure(arm.failed_reply(), "sweeping");
    }
  }

  void plot_sweep(const SweepResult& r, const std::string& path) const {
    const int w = 720, h = 400, left = 70, right = 20, top = 30, bottom = 50;
    cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
    if (r.samples.empty()) return;
    double x0 = 1e9, x1 = -1e9, y1 = o_.spike_ma * 1.2;
    for (const auto& s : r.samples) {
      x0 = std::min(x0, s.position_deg);
      x1 = std::max(x1, s.position_deg);
      y1 = std::max(y1, std::fabs(s.current_ma) * 1.1);
    }
    if (x1 - x0 < 1) x1 = x0 + 1;
    auto px = [&](double x) {
      return left + static_cast<int>((x - x0) / (x1 - x0) * (w - left - right));
    };
    auto py = [&](double y) {
      return top + static_cast<int>((y1 - y) / (2 * y1) * (h - top - bottom));
    };
    cv::rectangle(img, {left, top}, {w - right, h - bottom}, cv::Scalar(0, 0, 0), 1);
    cv::line(img, {left, py(0)}, {w - right, py(0)}, cv::Scalar(200, 200, 200), 1);
    for (const double lim : {o_.spike_ma, -o_.spike_ma})
      cv::line(img, {left, py(lim)}, {w - right, py(lim)}, cv::Scalar(0, 0, 220), 1, cv::LINE_AA);
    for (std::size_t i = 1; i < r.samples.size(); ++i) {
      const auto& a = r.samples[i - 1];
      const auto& b = r.samples[i];
      cv::line(img, {px(a.position_deg), py(a.current_ma)}, {px(b.position_deg), py(b.current_ma)},
               cv::Scalar(180, 90, 0), 1, cv::LINE_AA);
    }
    auto limit_line = [&](std::int32_t ticks, bool narrowed) {
      const double deg = p::position_to_rad(ticks) * 180 / p::kPi;
      if (deg < x0 || deg > x1) return;
      cv::line(img, {px(deg), top}, {px(deg), h - bottom},
               narrowed ? cv::Scalar(0, 150, 0) : cv::Scalar(150, 150, 150), 2);
    };
    limit_line(r.lo_after, r.lo_after != r.lo_before);
    limit_line(r.hi_after, r.hi_after != r.hi_before);
    char text[160];
    std::snprintf(text, sizeof text,
                  "%s (ID %d): current vs position; red: spike threshold, green: new limit",
                  r.joint.c_str(), r.id);
    cv::putText(img, text, {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
    std::snprintf(text, sizeof text, "%.0f deg", x0);
    cv::putText(img, text, {left, h - bottom + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
    std::snprintf(text, sizeof text, "%.0f deg", x1);
    cv::putText(img, text, {w - right - 60, h - bottom + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
    cv::putText(img, "position (servo frame)", {w / 2 - 70, h - 15}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(0, 0, 0), 1);
    std::snprintf(text, sizeof text, "+%.0f mA", y1);
    cv::putText(img, text, {5, top + 12}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
    std::snprintf(text, sizeof text, "-%.0f mA", y1);
    cv::putText(img, text, {5, h - bottom}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
    cv::imwrite(path, img);
  }

  // ---- step 6: the ZED Mini's side-by-side stream ----
  void camera() {
    if (o_.camera.empty() || o_.camera == "none") {
      say("  no --camera given: skipped (give /dev/videoN of the ZED Mini)");
      state_["steps"]["camera"]["skipped"] = true;
      return;
    }
    const bool device = o_.camera.rfind("/dev/", 0) == 0;
    cv::VideoCapture cap;
    if (device) {
      cap.open(o_.camera, cv::CAP_V4L2);
      cap.set(cv::CAP_PROP_FOURCC, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'));
      cap.set(cv::CAP_PROP_FRAME_WIDTH, 2560);
      cap.set(cv::CAP_PROP_FRAME_HEIGHT, 720);
      cap.set(cv::CAP_PROP_FPS, 30);
    } else {
      cap.open(o_.camera);
    }
    if (!cap.isOpened())
      throw StepFailed("cannot open the camera " + o_.camera +
                       ": is the ZED Mini plugged into a USB 3 port? (v4l2-ctl --list-devices)");
    cv::Mat frame, last;
    int frames = 0;
    const auto t0 = SteadyClock::now();
    const auto until = t0 + std::chrono::milliseconds(static_cast<long>(o_.camera_seconds * 1000));
    while (SteadyClock::now() < until && cap.read(frame) && !frame.empty()) {
      ++frames;
      frame.copyTo(last);
      check_stop();
    }
    const double seconds = std::chrono::duration<double>(SteadyClock::now() - t0).count();
    if (frames == 0 || last.empty())
      throw StepFailed(o_.camera + " opened but gave no frame in " + num(o_.camera_seconds, 1) +
                       " s");
    const double fps = device ? frames / seconds : cap.get(cv::CAP_PROP_FPS);
    const int width = last.cols, height = last.rows;
    json j = {{"device", o_.camera}, {"width", width},
              {"height", height},    {"frames", frames},
              {"fps", fps},          {"fps_source", device ? "measured" : "file's nominal rate"}};
    // ZED modes, side by side: HD2K 4416x1242, HD1080 3840x1080, HD720 2560x720, VGA 1344x376.
    const std::pair<int, int> modes[] = {{4416, 1242}, {3840, 1080}, {2560, 720}, {1344, 376}};
    const bool known = std::any_of(std::begin(modes), std::end(modes), [&](const auto& m) {
      return m.first == width && m.second == height;
    });
    if (!known) {
      throw StepFailed(o_.camera + " delivers " + std::to_string(width) + "x" +
                       std::to_string(height) +
                       ", not a ZED side-by-side mode (2560x720, 1344x376, 3840x1080, 4416x1242): "
                       "a single camera, or the ZED opened at another size");
    }
    const cv::Mat l = last(cv::Rect(0, 0, width / 2, height));
    const cv::Mat rgt = last(cv::Rect(width / 2, 0, width / 2, height));
    cv::Mat diff;
    cv::absdiff(l, rgt, diff);
    const double mean_diff = cv::mean(diff)[0];
    j["left_right_mean_abs_diff"] = mean_diff;
    const auto png = (fs::path(o_.out) / "camera.png").string();
    cv::imwrite(png, last);
    j["frame"] = png;
    state_["steps"]["camera"] = j;
    if (mean_diff < 0.5)
      throw StepFailed("the two halves of " + o_.camera +
                       " are identical: not a stereo pair (a duplicated mono stream?)");
    if (fps < 10)
      throw StepFailed(o_.camera + " gives " + num(fps, 1) +
                       " frames/s; the loop needs 25-30 (USB 2 port? another program using it?)");
    say("  " + std::to_string(width) + "x" + std::to_string(height) + " side by side (two " +
        std::to_string(width / 2) + "x" + std::to_string(height) + " eyes), " + num(fps, 1) +
        " frames/s, halves differ by " + num(mean_diff, 1) + " grey levels; frame in " + png);
  }

  // ---- step 7: the calibration file the host loop loads, and the report ----
  void write_outputs() {
    save_calibration();
    // Load it the way `avaloha run` will: a file the loop refuses is a failure here.
    const auto cal = hal::load_calibration(calibration_path().string());
    hal::JointMap map(cal);
    json joints = json::array();
    std::ofstream md(fs::path(o_.out) / "report.md");
    md << "# Bring-up of the " << layout_.name << " arm on " << o_.bus.port << "\n\n"
       << "| joint | ID | offset rad | direction | limits (ticks) |\n|---|---|---|---|---|\n";
    for (int j = 0; j < map.size(); ++j) {
      double offset = 0;
      int dir = 1;
      for (const auto& [name, jc] : cal.joints)
        if (name == map.joint_name(j)) offset = jc.offset, dir = jc.direction;
      md << "| " << map.joint_name(j) << " | " << int{map.id(j)} << " | " << offset << " | " << dir
         << " | " << map.min_ticks(j) << " .. " << map.max_ticks(j) << " |\n";
      joints.push_back({{"joint", std::string(map.joint_name(j))},
                        {"id", map.id(j)},
                        {"offset", offset},
                        {"direction", dir},
                        {"min_ticks", map.min_ticks(j)},
                        {"max_ticks", map.max_ticks(j)}});
    }
    md << "\nWritten to the servos:\n\n";
    for (const auto& w : state_["written"])
      md << "- " << w["step"].get<std::string>() << ": ID " << w["id"] << " "
         << w["register"].get<std::string>() << " " << w["from"].dump() << " -> " << w["to"].dump()
         << "\n";
    if (state_["steps"].contains("sweep") && state_["steps"]["sweep"].contains("joints")) {
      md << "\n## Sweeps\n\n";
      for (const auto& s : state_["steps"]["sweep"]["joints"]) {
        md << "- " << s["joint"].get<std::string>() << ": peak "
           << s["peak_current_ma"].get<double>() << " mA";
        for (const auto& e : s["events"])
          md << "; " << e.get<std::string>();
        md << " ![" << s["joint"].get<std::string>() << "]("
           << fs::path(s["plot"].get<std::string>()).filename().string() << ")\n";
      }
    }
    if (state_["steps"].contains("camera") && state_["steps"]["camera"].contains("width")) {
      const auto& c = state_["steps"]["camera"];
      md << "\n## Camera\n\n"
         << c["width"] << "x" << c["height"] << " at " << c["fps"] << " frames/s ("
         << c["fps_source"].get<std::string>() << "), ![frame](camera.png)\n";
    }
    state_["calibration"] = {{"path", calibration_path().string()}, {"joints", joints}};
    say("  calibration: " + calibration_path().string() +
        " (in a run config: \"arms\": [{\"name\": \"middle\", \"port\": \"" + o_.bus.port +
        "\", \"calibration\": \"" + calibration_path().string() + "\"}])");
    say("  report: " + (fs::path(o_.out) / "report.md").string());
  }

  Options o_;
  const p::ArmLayout& layout_;
  Operator& op_;
  bool interactive_ = false;
  std::optional<hal::DxlBus> bus_;
  json state_;
  hal::ArmCalibration calibration_;
  std::string current_step_;
  int retries_ = 0;
};

}  // namespace

BringupResult run_bringup(const BringupOptions& o, Operator& op) {
  const auto* layout = p::find_layout(o.layout);
  if (!layout || o.layout == "three_arms")
    throw ConfigError("--layout '" + o.layout + "': use av7, vx300s or wx250s");
  if (!(o.sweep_speed_deg_s > 0 && o.sweep_speed_deg_s <= 90))
    throw ConfigError("--sweep-speed-deg-s must be in (0, 90]");
  if (!(o.spike_ma > 0) || !(o.sweep_rate_hz >= 5 && o.sweep_rate_hz <= 200) ||
      !(o.margin_deg >= 0) || !(o.sweep_range_deg > 0))
    throw ConfigError(
        "--spike-ma and --sweep-range-deg must be > 0, --sweep-rate-hz 5..200, --margin-deg >= 0");
  const std::vector<std::string> steps = bringup_steps(o.steps);
  Bringup b(o, *layout, op);
  BringupResult result;
  int& rc = result.exit_code;
  std::string& why = result.why;
  for (const auto& s : steps) {
    try {
      b.run_step(s);
    } catch (const NotApproved& e) {
      why = e.what();
      rc = 3;
    } catch (const StepFailed& e) {
      why = e.what();
      rc = 1;
    }
    if (rc != 0) {
      b.note_failure(why);
      result.stopped_at = s;
      break;
    }
  }
  result.summary = b.summary();
  return result;
}

std::vector<std::string> bringup_steps(const std::string& spec) {
  std::vector<std::string> steps;
  if (spec == "all") {
    steps.assign(std::begin(kStepNames), std::end(kStepNames));
    return steps;
  }
  std::stringstream in(spec);
  for (std::string s; std::getline(in, s, ',');) {
    if (std::find(std::begin(kStepNames), std::end(kStepNames), s) == std::end(kStepNames))
      throw ConfigError("--steps: unknown step '" + s +
                        "'; steps: discover, configure, zero, directions, sweep, camera, write "
                        "(or all)");
    steps.push_back(s);
  }
  return steps;
}

}  // namespace avaloha::app
