// The bring-up procedure's parts, shared by its steps' files (private to bring-up): the
// Bringup class (output and questions, bus helpers, state), its step methods declared here and
// defined one step a file (discover.cpp, configure.cpp, zero_directions.cpp, sweep.cpp,
// camera_write.cpp), and the helpers they share.
//
// The guided bring-up of an arm on its bus (the 7-DoF AV arm by default): find
// the servos across baud rates and put a replacement in its place, configure modes and limits
// (the pan servo's new role), check the shadows, zero and direction calibration with torque off,
// a watched slow sweep of the wrist joints, a camera check, and the calibration file the host loop
// loads plus a report with plots. Every step shows its changes before it writes them and can run
// again; Ctrl-C is only honoured between writes and leaves the arm holding or limp.
#pragma once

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
#include "app/config_error.hpp"
#include "hal/dxl_arm.hpp"
#include "hal/dxl_bus.hpp"
#include "hal/robot.hpp"
#include "hal/servo_maintenance.hpp"
#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "protocol/arm_layout.hpp"
#include "protocol/control_table.hpp"
#include "protocol/units.hpp"
#include "sweep_servo_arm.hpp"

namespace avaloha::app::bringup_detail {

namespace fs = std::filesystem;
namespace p = avaloha::protocol;
using json = nlohmann::json;
using SteadyClock = std::chrono::steady_clock;

inline constexpr const char* kStepNames[] = {"discover", "configure", "zero", "directions",
                                             "sweep",    "camera",    "write"};

using StepFailed = BringupFault;
using NotApproved = BringupNotApproved;
using Options = BringupOptions;

// 0,1,2,3,7 -> "0-3,7".
inline std::string ranges(const std::vector<std::uint8_t>& ids) {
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
inline std::optional<hal::DxlBus> open_bus_for(const BringupBus& o, Operator& op) {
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

inline std::string num(double v, int precision = 0) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(precision) << v;
  return s.str();
}

inline std::string hex(int v) {
  std::ostringstream s;
  s << "0x" << std::hex << v;
  return s.str();
}

inline std::string hw_error_names(int bits) {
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
inline std::string positive_hint(std::string_view joint) {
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

  // A servo-maintenance failure as the step's: a stop between two writes, a lost port, or what
  // the servo or the check said.
  [[noreturn]] void maintenance_failure(const hal::maintenance::MaintenanceError& e,
                                        const std::string& doing) {
    using K = hal::maintenance::MaintenanceError::Kind;
    if (e.kind == K::kStopped)
      throw StepFailed("stopped by Ctrl-C between two writes; every write so far completed");
    if (e.kind == K::kAdapterLost)
      throw StepFailed(o_.bus.port + " went away while " + doing +
                       " (USB unplugged or power lost); the servos keep their last goal. Plug it "
                       "back in and run this step again");
    if (e.kind == K::kNoAnswer) throw StepFailed(e.message + "; run the discover step again");
    throw StepFailed(doing + ": " + e.message);
  }

  // One servo transaction, tried again after a lost or garbled reply (both are idempotent here),
  // each time waiting longer for it; a lost port or a servo's refusal is final.
  template <class Op>
  hal::ServoReply with_retries(Op&& op) {
    hal::ServoReply r;
    hal::SlowerEachTry slower(bus().timing());
    for (int attempt = 0; attempt < 3; ++attempt) {
      slower.before_try(attempt);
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
  void discover();

  // ---- step 2: modes, limits, the pan servo's new role, the shadows ----
  void configure();

  void check_shadows();

  // ---- step 3: zero with torque off at the reference pose ----
  void zero();

  // ---- step 4: which way each joint turns, moved by hand ----
  void directions();

  // ---- step 5: slow sweeps of the wrist with torque on, watching current ----
  using Sample = SweepServoArm::Sample;
  struct SweepResult {
    std::string joint;
    std::uint8_t id;
    std::vector<Sample> samples;
    std::int32_t lo_before, hi_before, lo_after, hi_after;
    std::vector<std::string> events;
  };

  std::vector<std::string> sweep_joints() const;

  void hold_all();

  void sweep();

  // One joint swept by host::SweepController in host::Loop over that servo (SweepServoArm), on
  // the monotonic clock at --sweep-rate-hz; the limits narrow where it met resistance.
  SweepResult sweep_joint(const std::string& joint);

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

  void plot_sweep(const SweepResult& r, const std::string& path) const;

  // ---- step 6: the ZED Mini's side-by-side stream ----
  void camera();

  // ---- step 7: the calibration file the host loop loads, and the report ----
  void write_outputs();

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

}  // namespace avaloha::app::bringup_detail
