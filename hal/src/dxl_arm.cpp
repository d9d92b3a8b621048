// The Dynamixel arm: calibration files, the joint <-> tick map and the per-tick bus transactions.
#include "hal/dxl_arm.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "hal/json_file.hpp"
#include "protocol/control_table.hpp"
#include "protocol/robot_description.hpp"
#include "protocol/units.hpp"

namespace avaloha::hal {

namespace p = avaloha::protocol;
using json = nlohmann::json;

namespace {
// 0.05 rad is 33 ticks: the real grippers span about 1 rad (avaloha_facts 1.7).
constexpr double kMinGripperSpan = 0.05;
// Present Current (or Load) 126, Present Velocity 128, Present Position 132: one 10-byte block.
constexpr std::uint16_t kReadAddress = p::reg::kPresentCurrent;
constexpr std::uint16_t kReadLength = 10;

std::string slot_label(const p::ServoSlot& s) {
  return "ID " + std::to_string(s.id) + " (" + std::string(s.joint) + ")";
}
}  // namespace

std::optional<ArmCalibration> default_calibration(std::string_view bus_name) {
  // The robot description has the original system's constants (avaloha_facts 1.7).
  const auto* d = p::find_arm(bus_name);
  if (d == nullptr) return std::nullopt;
  ArmCalibration c;
  c.layout = d->layout;
  if (d->has_gripper) c.gripper = GripperCalibration{d->gripper.open, d->gripper.close};
  return c;
}

namespace {
ArmCalibration calibration_from_json(const json& j, const std::string& where);
}  // namespace

ArmCalibration load_calibration(const std::string& path) {
  return calibration_from_json(read_json_file(path, "calibration file"),
                               "calibration file " + path);
}

ArmCalibration calibration_from_text(const std::string& text, const std::string& where) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw std::runtime_error(where + " is not valid JSON: " + json_message(e));
  }
  return calibration_from_json(j, where);
}

namespace {
ArmCalibration calibration_from_json(const json& j, const std::string& where) {
  auto bad = [&](const std::string& what) { return std::runtime_error(where + ": " + what); };
  if (!j.is_object() || !j.contains("layout") || !j["layout"].is_string())
    throw bad("needs \"layout\": one of vx300s, wx250s, av7");
  ArmCalibration c;
  c.layout = j["layout"].get<std::string>();
  if (j.contains("arm")) {
    if (!j["arm"].is_string()) throw bad("\"arm\" must be the bus it was made for, a string");
    c.arm = j["arm"].get<std::string>();
  }
  for (const auto& [key, _] : j.items()) {
    if (key != "layout" && key != "joints" && key != "gripper" && key != "arm")
      throw bad("unknown field \"" + key + "\" (layout, arm, joints, gripper)");
  }
  if (j.contains("joints")) {
    if (!j["joints"].is_object())
      throw bad("\"joints\" must map joint names to {offset, direction}");
    for (const auto& [name, v] : j["joints"].items()) {
      JointCalibration jc;
      if (!v.is_object())
        throw bad("joint \"" + name + "\" must be {\"offset\": rad, \"direction\": 1|-1}");
      if (v.contains("offset")) {
        if (!v["offset"].is_number() || !std::isfinite(v["offset"].get<double>()))
          throw bad("joint \"" + name + "\": offset must be a finite number of radians");
        jc.offset = v["offset"].get<double>();
      }
      if (v.contains("direction")) {
        if (!v["direction"].is_number_integer() ||
            (v["direction"].get<int>() != 1 && v["direction"].get<int>() != -1))
          throw bad("joint \"" + name + "\": direction must be 1 or -1");
        jc.direction = v["direction"].get<int>();
      }
      for (const char* key : {"min_position", "max_position"}) {
        if (!v.contains(key)) continue;
        if (!v[key].is_number_integer() || v[key].get<long>() < 0 || v[key].get<long>() > 4095)
          throw bad("joint \"" + name + "\": " + key + " must be a servo tick 0..4095");
        (std::string_view(key) == "min_position" ? jc.min_position : jc.max_position) =
            v[key].get<std::int32_t>();
      }
      for (const auto& [field, _] : v.items()) {
        if (field != "offset" && field != "direction" && field != "min_position" &&
            field != "max_position")
          throw bad("joint \"" + name + "\": unknown field \"" + field +
                    "\" (offset, direction, min_position, max_position)");
      }
      if (jc.min_position && jc.max_position && *jc.min_position >= *jc.max_position)
        throw bad("joint \"" + name + "\": min_position must be below max_position");
      c.joints.emplace_back(name, jc);
    }
  }
  if (j.contains("gripper")) {
    const auto& g = j["gripper"];
    if (!g.is_object() || !g.contains("open") || !g.contains("close") || !g["open"].is_number() ||
        !g["close"].is_number())
      throw bad("\"gripper\" must be {\"open\": rad, \"close\": rad} (servo angles)");
    c.gripper = GripperCalibration{g["open"].get<double>(), g["close"].get<double>()};
  }
  try {
    JointMap check(c);
  } catch (const std::invalid_argument& e) {
    throw bad(e.what());
  }
  return c;
}

}  // namespace

std::string calibration_json(const ArmCalibration& c) {
  json j;
  j["layout"] = c.layout;
  if (!c.arm.empty()) j["arm"] = c.arm;
  j["joints"] = json::object();
  for (const auto& [name, jc] : c.joints) {
    json v = {{"offset", jc.offset}, {"direction", jc.direction}};
    if (jc.min_position) v["min_position"] = *jc.min_position;
    if (jc.max_position) v["max_position"] = *jc.max_position;
    j["joints"][name] = v;
  }
  if (c.gripper) j["gripper"] = {{"open", c.gripper->open}, {"close", c.gripper->close}};
  return j.dump(2);
}

// ---- JointMap --------------------------------------------------------------------------------

JointMap::JointMap(const ArmCalibration& c) {
  layout_ = p::find_layout(c.layout);
  if (layout_ == nullptr || c.layout == "three_arms")
    throw std::invalid_argument("unknown arm layout '" + c.layout + "' (vx300s, wx250s, av7)");
  for (const auto& s : layout_->servos) {
    if (!s.commanded) continue;
    ids_.push_back(s.id);
    slots_.push_back(&s);
    cal_.push_back({});
    min_ticks_.push_back(s.min_position);
    max_ticks_.push_back(s.max_position);
    if (s.joint == "gripper") gripper_index_ = static_cast<int>(ids_.size()) - 1;
  }
  for (const auto& [name, jc] : c.joints) {
    // clang 14 cannot capture a structured binding: by a named reference.
    auto it = std::find_if(slots_.begin(), slots_.end(),
                           [&joint = name](const p::ServoSlot* s) { return s->joint == joint; });
    if (it == slots_.end()) {
      std::string known;
      for (const auto* s : slots_)
        known += " " + std::string(s->joint);
      throw std::invalid_argument("no joint '" + name + "' in layout " + c.layout +
                                  "; joints:" + known);
    }
    const auto* slot = *it;
    // A joint's zero lies within the servo's one turn (ticks 0..4095 are -pi..pi): an offset
    // past that is a mistake, and a large one (1e17) loses the tick in rounding, so the arm
    // would be sent elsewhere than where it is.
    if (!(std::fabs(jc.offset) <= p::kPi))
      throw std::invalid_argument("joint '" + name + "': offset " + std::to_string(jc.offset) +
                                  " rad is outside the servo's turn (-pi..pi); measure it again "
                                  "(avaloha bringup)");
    if (jc.direction != 1 && jc.direction != -1)
      throw std::invalid_argument("joint '" + name + "': direction must be 1 or -1");
    const auto lo = jc.min_position.value_or(slot->min_position);
    const auto hi = jc.max_position.value_or(slot->max_position);
    if (lo < slot->min_position || hi > slot->max_position || lo >= hi)
      throw std::invalid_argument("joint '" + name + "': limits " + std::to_string(lo) + ".." +
                                  std::to_string(hi) + " must lie inside the layout's " +
                                  std::to_string(slot->min_position) + ".." +
                                  std::to_string(slot->max_position) + " ticks");
    cal_[it - slots_.begin()] = jc;
    min_ticks_[it - slots_.begin()] = lo;
    max_ticks_[it - slots_.begin()] = hi;
  }
  if (gripper_index_ >= 0) {
    if (!c.gripper)
      throw std::invalid_argument("layout " + c.layout +
                                  " has a gripper: give its open and close angles");
    // Both angles where the gripper servo's limits let it go, and far enough apart that the
    // servo's own noise is not a large part of the 0..1 range.
    const auto& gs = *slots_[static_cast<std::size_t>(gripper_index_)];
    const double lo = p::position_to_rad(gs.min_position), hi = p::position_to_rad(gs.max_position);
    for (const auto& [what, v] : {std::pair{"open", c.gripper->open}, {"close", c.gripper->close}})
      if (!(v >= lo && v <= hi))
        throw std::invalid_argument(std::string("gripper ") + what + " angle " + std::to_string(v) +
                                    " rad is outside the servo's limits (" + std::to_string(lo) +
                                    ".." + std::to_string(hi) + " rad)");
    if (!(std::fabs(c.gripper->open - c.gripper->close) >= kMinGripperSpan))
      throw std::invalid_argument("gripper open and close angles must be at least " +
                                  std::to_string(kMinGripperSpan) + " rad apart");
    gripper_ = *c.gripper;
  }
}

double JointMap::to_joint(int j, std::int32_t ticks) const noexcept {
  const double angle = p::position_to_rad(ticks);
  if (j == gripper_index_) return (angle - gripper_.close) / (gripper_.open - gripper_.close);
  return cal_[j].direction * angle + cal_[j].offset;
}

double JointMap::velocity_to_joint(int j, std::int32_t units) const noexcept {
  const double w = p::velocity_to_rad_s(units);
  if (j == gripper_index_) return w / (gripper_.open - gripper_.close);
  return cal_[j].direction * w;
}

double JointMap::servo_angle(int j, double value) const noexcept {
  if (j == gripper_index_) return gripper_.close + value * (gripper_.open - gripper_.close);
  return (value - cal_[j].offset) * cal_[j].direction;
}

double JointMap::to_ticks_exact(int j, double value) const noexcept {
  return servo_angle(j, value) / p::kRadPerTick + p::kCenterTick;
}

double JointMap::velocity_to_ticks(int j, double joint_velocity) const noexcept {
  const double w = j == gripper_index_ ? joint_velocity * (gripper_.open - gripper_.close)
                                       : joint_velocity * cal_[j].direction;
  return w / p::kRadPerTick;
}

std::int32_t JointMap::to_ticks(int j, double value) const noexcept {
  const double t = std::round(servo_angle(j, value) / p::kRadPerTick) + p::kCenterTick;
  return static_cast<std::int32_t>(std::clamp<double>(t, min_ticks_[j], max_ticks_[j]));
}

bool JointMap::narrow_ticks(int j, std::int32_t lo, std::int32_t hi) noexcept {
  const std::int32_t a = std::max(min_ticks_[j], lo), b = std::min(max_ticks_[j], hi);
  if (a >= b) return false;
  min_ticks_[j] = a;
  max_ticks_[j] = b;
  return true;
}

void JointMap::limits(int j, double& lower, double& upper) const noexcept {
  if (j == gripper_index_) {
    lower = 0.0;
    upper = 1.0;
    return;
  }
  const double a = to_joint(j, min_ticks_[j]);
  const double b = to_joint(j, max_ticks_[j]);
  lower = std::min(a, b);
  upper = std::max(a, b);
}

// ---- DxlArm ----------------------------------------------------------------------------------

DxlArm::DxlArm(DxlArmConfig config) : config_(std::move(config)), map_(config_.calibration) {}

std::int64_t DxlArm::read_wire_ns() const noexcept {
  if (!bus_ || !read_group_) return 0;
  const auto bytes = read_group_->request_bytes() + read_group_->reply_bytes();
  return static_cast<std::int64_t>(bytes * 10 * 1e9 / bus_->baud());
}

std::int64_t DxlArm::write_wire_ns() const noexcept {
  if (!bus_ || !write_group_ || !config_.commanded) return 0;  // a leader is never written
  return static_cast<std::int64_t>(write_group_->request_bytes() * 10 * 1e9 / bus_->baud());
}

std::string_view DxlArm::why() const noexcept {
  if (tick_why_[0] != '\0') return tick_why_.data();
  return why_;
}

bool DxlArm::fail(std::string why) {
  why_ = config_.name + " on " + config_.bus.path + ": " + std::move(why);
  return false;
}

ServoReply DxlArm::setup_read(std::uint8_t id, std::uint16_t address, std::uint16_t length) {
  ServoReply r{};
  SlowerEachTry slower(bus_->timing());
  for (int i = 0; i < std::max(1, config_.setup_attempts); ++i) {
    slower.before_try(i);
    r = bus_->read(id, address, length);
    if (r.link_ok()) break;
  }
  return r;
}

ServoReply DxlArm::setup_write(std::uint8_t id, std::uint16_t address, std::uint8_t size,
                               std::int32_t value) {
  ServoReply r{};
  SlowerEachTry slower(bus_->timing());
  for (int i = 0; i < std::max(1, config_.setup_attempts); ++i) {
    slower.before_try(i);
    r = bus_->write_value(id, address, size, value);
    if (r.link_ok()) break;
  }
  return r;
}

bool DxlArm::write_all(std::uint16_t address, std::uint8_t size, std::int32_t value) {
  for (int j = 0; j < map_.size(); ++j) {
    const auto r = setup_write(map_.id(j), address, size, value);
    if (!r.ok()) {
      return fail("writing register " + std::to_string(address) + " of " +
                  slot_label(map_.slot(j)) + " failed: " + link_status_name(r.link) +
                  (r.servo_error() ? " (servo error " + std::to_string(r.error & 0x7F) + ")" : ""));
    }
  }
  return true;
}

bool DxlArm::configure() {
  tick_why_[0] = '\0';
  if (!bus_) {
    auto bus = DxlBus::open(config_.bus);
    if (!bus) {
      state_ = ArmState::kUnconfigured;
      return fail(bus.error().message);
    }
    bus_.emplace(std::move(bus.value()));
  }
  // Every servo of the layout must answer, with the model the layout says.
  std::string missing, wrong;
  const auto& layout = map_.layout();
  for (const auto& s : layout.servos) {
    PingReply r{};
    SlowerEachTry slower(bus_->timing());
    for (int round = 0; round < std::max(1, config_.ping_rounds); ++round) {
      slower.before_try(round);
      r = bus_->ping(s.id);
      if (r.link == LinkStatus::kOk) break;
    }
    if (r.link != LinkStatus::kOk) {
      missing += (missing.empty() ? "" : ", ") + slot_label(s);
    } else if (r.model != s.model) {
      const auto* got = p::find_model(r.model);
      const auto* want = p::find_model(s.model);
      wrong += (wrong.empty() ? "" : "; ") + slot_label(s) + " is model " +
               std::to_string(r.model) + (got ? " (" + std::string(got->name) + ")" : "") +
               ", the " + std::string(layout.name) + " layout expects " + std::to_string(s.model) +
               (want ? " (" + std::string(want->name) + ")" : "");
    }
  }
  if (!missing.empty()) {
    state_ = ArmState::kUnconfigured;
    return fail("servo " + missing +
                " did not answer a ping: check its power, the daisy-chain cable into it and its "
                "ID/baud (avaloha dxl scan)");
  }
  if (!wrong.empty()) {
    state_ = ArmState::kUnconfigured;
    return fail(wrong + ": is this the right bus for this arm?");
  }
  // A shadow that disagrees with its master fights it once torque is on.
  for (const auto& s : layout.servos) {
    if (s.commanded || s.secondary_id == 255) continue;
    const auto* master = p::find_slot(layout, s.secondary_id);
    if (master == nullptr) continue;
    const auto rs = setup_read(s.id, p::reg::kPresentPosition, 4);
    if (!rs.ok()) {
      state_ = ArmState::kUnconfigured;
      return fail("cannot read the position of shadow " + slot_label(s) + " (" +
                  link_status_name(rs.link) + "): its agreement with its master is unchecked");
    }
    const std::int32_t shadow_ticks = p::get_le_signed(rs.data.subspan(0, 4));
    const auto rm = setup_read(master->id, p::reg::kPresentPosition, 4);
    if (!rm.ok()) {
      state_ = ArmState::kUnconfigured;
      return fail("cannot read the position of " + slot_label(*master) + " (" +
                  link_status_name(rm.link) + "): its shadow's agreement is unchecked");
    }
    const std::int32_t master_ticks = p::get_le_signed(rm.data.subspan(0, 4));
    if (std::abs(shadow_ticks - master_ticks) > config_.shadow_tolerance_ticks) {
      state_ = ArmState::kUnconfigured;
      return fail("shadow " + slot_label(s) + " reads " + std::to_string(shadow_ticks) +
                  " but its master " + slot_label(*master) + " reads " +
                  std::to_string(master_ticks) +
                  ": set the shadow's Homing Offset (register 20) to the difference, or check "
                  "the horn screws");
    }
  }
  // The servos' own limit registers bound the joint too: a limit narrowed in the servo (at
  // bring-up, or by hand) is the safety envelope's as well. Position mode only: a gripper in
  // current-based position mode does not clamp to them.
  for (int j = 0; j < map_.size(); ++j) {
    if (map_.is_gripper(j)) continue;
    const auto r = setup_read(map_.id(j), p::reg::kMaxPositionLimit, 8);  // max 48, min 52
    if (!r.ok()) {
      // Unread, they would bound nothing: the envelope must not lose them to a lost reply.
      state_ = ArmState::kUnconfigured;
      return fail("cannot read the position limit registers of " + slot_label(map_.slot(j)) + " (" +
                  link_status_name(r.link) + ")");
    }
    const std::int32_t hi = p::get_le_signed(r.data.subspan(0, 4));
    const std::int32_t lo = p::get_le_signed(r.data.subspan(4, 4));
    if (!map_.narrow_ticks(j, lo, hi)) {
      state_ = ArmState::kUnconfigured;
      return fail(slot_label(map_.slot(j)) + "'s position limit registers (" + std::to_string(lo) +
                  ".." + std::to_string(hi) + ") leave nothing of the joint's range (" +
                  std::to_string(map_.min_ticks(j)) + ".." + std::to_string(map_.max_ticks(j)) +
                  " ticks): set Min/Max Position Limit (registers 52 / 48) again, or bring it up "
                  "(avaloha bringup)");
    }
  }
  // Torque off first (the mode is in EEPROM). A leader stays limp for the operator's hand
  // whoever left it torqued; its gripper gets the gripper's mode below (the original asks
  // current-based position, which the WidowX's XL430 gripper does not have: position), its
  // joints keep theirs.
  if (!write_all(p::reg::kTorqueEnable, 1, 0)) return false;
  for (int j = 0; j < map_.size(); ++j) {
    if (!config_.commanded && !map_.is_gripper(j)) continue;
    // Position mode; the gripper current-based position (ALOHA's choice) where it has current.
    const auto* model = p::find_model(map_.slot(j).model);
    const std::int32_t mode = map_.is_gripper(j) && model && model->has_current_sensing ? 5 : 3;
    const auto r = setup_write(map_.id(j), p::reg::kOperatingMode, 1, mode);
    if (!r.ok())
      return fail("setting the operating mode of " + slot_label(map_.slot(j)) +
                  " failed: " + link_status_name(r.link));
  }
  std::vector<std::uint8_t> ids;
  for (int j = 0; j < map_.size(); ++j)
    ids.push_back(map_.id(j));
  read_group_.emplace(ids, kReadAddress, kReadLength, true);
  write_group_.emplace(ids, p::reg::kGoalPosition, 4);
  watchdog_group_.emplace(ids, p::reg::kBusWatchdog, 1);
  seen_.fill(false);
  state_ = ArmState::kInactive;
  return true;
}

bool DxlArm::activate() {
  if (state_ == ArmState::kUnconfigured || !bus_) return fail("activate before configure");
  tick_why_[0] = '\0';
  SlowerEachTry slower(bus_->timing());
  auto s = bus_->read(*read_group_);
  for (int i = 1; i < config_.setup_attempts && s.link_errors > 0 && !s.port_lost; ++i) {
    slower.before_try(i);
    s = bus_->read(*read_group_);
  }
  if (!s.all_ok()) {
    for (const auto& r : read_group_->replies()) {
      if (!r.ok()) {
        const auto* slot = p::find_slot(map_.layout(), r.id);
        return fail("cannot read the present position of " +
                    (slot ? slot_label(*slot) : std::to_string(r.id)) + " (" +
                    link_status_name(r.link) + "): not activating");
      }
    }
  }
  for (int j = 0; j < map_.size(); ++j) {
    ticks_[j] = read_group_->value(j, p::reg::kPresentPosition, 4);
    seen_[j] = true;
  }
  if (config_.commanded) {
    // A watchdog that tripped (a host that died) locks the goals until it is cleared.
    if (!write_all(p::reg::kBusWatchdog, 1, 0)) return false;
    // Unicast writes, not a sync write: a lockstep firmware-sim steps on sync writes only.
    for (int j = 0; j < map_.size(); ++j) {
      const auto r = setup_write(map_.id(j), p::reg::kGoalPosition, 4, ticks_[j]);
      if (!r.ok()) {
        deactivate();
        return fail("setting the goal of " + slot_label(map_.slot(j)) +
                    " to its present position "
                    "failed: " +
                    link_status_name(r.link));
      }
    }
    if (!write_all(p::reg::kTorqueEnable, 1, 1)) {
      deactivate();
      return false;
    }
  }
  arm_watchdog_ = config_.commanded && bus_watchdog_units() > 0;
  state_ = ArmState::kActive;
  return true;
}

int DxlArm::bus_watchdog_units() const noexcept {
  if (config_.bus_watchdog_ms <= 0) return 0;
  return std::min(127, (config_.bus_watchdog_ms + 19) / 20);
}

bool DxlArm::deactivate() {
  if (!bus_) return true;
  bool ok = true;
  if (config_.commanded) {
    for (int j = 0; j < map_.size(); ++j) {
      // Retried: a torque-off lost on a noisy bus leaves an arm stiff that everyone thinks is
      // limp (at least twice, whatever setup_attempts says).
      auto r = setup_write(map_.id(j), p::reg::kTorqueEnable, 1, 0);
      if (!r.ok()) r = setup_write(map_.id(j), p::reg::kTorqueEnable, 1, 0);
      ok = ok && r.ok();
    }
    // Disarmed after torque off (it only acts with torque on), so tools find it at 0.
    for (int j = 0; j < map_.size() && bus_watchdog_units() > 0; ++j)
      setup_write(map_.id(j), p::reg::kBusWatchdog, 1, 0);
  }
  arm_watchdog_ = false;
  if (state_ != ArmState::kUnconfigured) state_ = ArmState::kInactive;
  if (!ok) return fail("torque off was not confirmed by every servo: switch the arm's power off");
  return true;
}

IoStatus DxlArm::read(JointState& out) noexcept {
  if (state_ == ArmState::kUnconfigured || !read_group_) return out.status = IoStatus::kNotReady;
  const auto s = bus_->read(*read_group_);
  out.stamp_ns = config_.clock ? config_.clock->now_ns() : MonotonicClock().now_ns();
  IoStatus status = s.all_ok() ? IoStatus::kOk : IoStatus::kStale;
  for (int j = 0; j < map_.size(); ++j) {
    const auto& r = read_group_->reply(j);
    if (r.alert()) {
      std::snprintf(tick_why_.data(), tick_why_.size(),
                    "servo ID %u (%.*s) raised its alert (overload, overheating or voltage; "
                    "register 70 says which): reboot it before going on",
                    static_cast<unsigned>(r.id), static_cast<int>(map_.joint_name(j).size()),
                    map_.joint_name(j).data());
      status = IoStatus::kFault;
    }
    if (!r.link_ok()) continue;
    current_[j] = read_group_->value(j, p::reg::kPresentCurrent, 2);
    velocity_[j] = read_group_->value(j, p::reg::kPresentVelocity, 4);
    ticks_[j] = read_group_->value(j, p::reg::kPresentPosition, 4);
    seen_[j] = true;
  }
  out.count = map_.size();
  for (int j = 0; j < map_.size(); ++j) {
    if (!seen_[j] && status == IoStatus::kOk) status = IoStatus::kStale;
    out.position[j] = map_.to_joint(j, ticks_[j]);
    out.velocity[j] = map_.velocity_to_joint(j, velocity_[j]);
    out.effort[j] = p::current_to_ma(current_[j]);
  }
  return out.status = status;
}

IoStatus DxlArm::write(std::span<const double> targets) noexcept {
  if (state_ != ArmState::kActive) return IoStatus::kNotReady;
  if (static_cast<int>(targets.size()) != map_.size()) return IoStatus::kFault;
  if (!config_.commanded) return IoStatus::kOk;
  for (int j = 0; j < map_.size(); ++j)
    write_group_->set(j, map_.to_ticks(j, targets[j]));
  const auto s = bus_->write(*write_group_);
  if (arm_watchdog_ && !s.port_lost) {
    for (int j = 0; j < map_.size(); ++j)
      watchdog_group_->set(j, bus_watchdog_units());
    bus_->write(*watchdog_group_);
    arm_watchdog_ = false;
  }
  return s.port_lost || s.link_errors ? IoStatus::kStale : IoStatus::kOk;
}

}  // namespace avaloha::hal
