#include "hal/servo_maintenance.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "protocol/units.hpp"

namespace avaloha::hal::maintenance {
namespace {

namespace p = avaloha::protocol;

using K = MaintenanceError::Kind;

Unexpected<MaintenanceError> error(K kind, std::string m, std::uint8_t id = 0,
                                   std::string subject = {}) {
  MaintenanceError e;
  e.kind = kind;
  e.message = std::move(m);
  e.id = id;
  e.subject = std::move(subject);
  return unexpected(std::move(e));
}
Unexpected<MaintenanceError> failure(const DxlBus& bus, const ServoReply& r) {
  return error(r.link == LinkStatus::kPortLost ? K::kAdapterLost : K::kBus,
               describe_failure(r, bus.baud()), r.id);
}

std::string hex(int v) {
  std::ostringstream s;
  s << "0x" << std::hex << v;
  return s.str();
}

void add_warnings(const FoundServo& f, std::vector<ScanWarning>& out) {
  using W = ScanWarning::Kind;
  const std::string id = "ID " + std::to_string(f.id);
  if (f.id == p::kFactoryId && f.baud == p::kFactoryBaud)
    out.push_back({W::kFactorySettings, f.id,
                   "ID 1 at 57600 bps looks like a replacement servo at factory settings; "
                   "give it its ID and 1 Mbps"});
  if (f.return_delay > 0)
    out.push_back({W::kReturnDelay, f.id,
                   id + " has a Return Delay Time of " + std::to_string(2 * f.return_delay) +
                       " us; each sync read pays it per servo"});
  if (f.hardware_error > 0)
    out.push_back({W::kHardwareError, f.id,
                   id + " reports hardware error " + hex(f.hardware_error) + "; reboot it"});
}

std::string joint_of(const FoundServo& f, const p::ArmLayout* label) {
  if (label) {
    const auto* s = p::find_slot(*label, f.id);
    return s ? std::string(s->joint) : "";
  }
  for (const auto& l : p::all_layouts()) {
    const auto* s = p::find_slot(l, f.id);
    if (s && s->model == f.model && l.name != "three_arms") return std::string(s->joint);
  }
  return "";
}

// The layouts the servos found at `baud` fit exactly.
void match_layouts(const std::vector<FoundServo>& found, std::uint32_t baud,
                   std::vector<LayoutMatch>& out) {
  std::size_t at_baud = 0;
  for (const auto& f : found)
    at_baud += f.baud == baud;
  for (const auto& layout : p::all_layouts()) {
    std::size_t hit = 0;
    for (const auto& slot : layout.servos)
      for (const auto& f : found)
        hit += f.baud == baud && f.id == slot.id && f.model == slot.model;
    if (hit == layout.servos.size() && at_baud == hit)
      out.push_back({std::string(layout.name), std::string(layout.description), baud});
  }
}

}  // namespace

bool MaintenanceError::bad_input() const noexcept {
  switch (kind) {
    case Kind::kBadValue:
    case Kind::kUnknownRegister:
    case Kind::kUnknownAddress:
    case Kind::kReadOnly:
    case Kind::kOutOfRange:
    case Kind::kCheckedMove:
    case Kind::kSafetyRegister:
      return true;
    default:
      return false;
  }
}

std::string model_name(std::uint16_t number) {
  const auto* m = p::find_model(number);
  return m ? std::string(m->name) : "model " + std::to_string(number);
}

Result<ScanReport> scan(DxlBus& bus, std::span<const std::uint8_t> ids,
                        std::span<const std::uint32_t> bauds, const ScanOptions& options) {
  // Unknown servos may still have the factory Return Delay Time of 500 us.
  bus.timing().return_delay = std::chrono::microseconds(508);
  ScanReport report;
  for (const auto baud : bauds) {
    if (bus.set_baud(baud) != PortErrorKind::kNone) {
      report.warnings.push_back(
          {ScanWarning::Kind::kBaudRefused, 0,
           bus.port().path() + " refused " + std::to_string(baud) + " bps; skipped"});
      continue;
    }
    if (options.at_baud) options.at_baud(baud);
    for (const auto id : ids) {
      if (options.stop && options.stop()) return error(K::kStopped, "the scan was stopped");
      const auto ping = bus.ping(id);
      if (ping.link == LinkStatus::kPortLost)
        return error(K::kAdapterLost, bus.port().path() + ": the adapter went away during the scan",
                     id);
      if (ping.link != LinkStatus::kOk) continue;
      FoundServo f;
      f.id = id;
      f.baud = baud;
      f.model = ping.model;
      f.firmware = ping.firmware;
      const auto read = [&](std::uint16_t address, std::uint16_t size) {
        ServoReply r;
        SlowerEachTry slower(bus.timing());
        for (int a = 0; a < std::max(1, options.attempts); ++a) {
          slower.before_try(a);
          r = bus.read(id, address, size);
          if (r.link != LinkStatus::kTimeout && r.link != LinkStatus::kCorrupt) break;
        }
        return r;
      };
      const auto eeprom = read(p::reg::kId, 6);
      if (eeprom.ok() && eeprom.data.size() == 6) {
        f.return_delay = eeprom.data[2];
        f.drive_mode = eeprom.data[3];
        f.operating_mode = eeprom.data[4];
        f.secondary_id = eeprom.data[5];
      }
      if (const auto t = read(p::reg::kTorqueEnable, 1); t.ok()) f.torque = t.data[0];
      if (const auto h = read(p::reg::kHardwareErrorStatus, 1); h.ok())
        f.hardware_error = h.data[0];
      f.joint = joint_of(f, options.label);
      add_warnings(f, report.warnings);
      report.servos.push_back(std::move(f));
    }
  }
  for (const auto baud : bauds)
    match_layouts(report.servos, baud, report.layouts);
  return report;
}

Result<const p::ModelInfo*> probe_model(DxlBus& bus, std::uint8_t id) {
  const auto ping = bus.ping(id);
  if (ping.link != LinkStatus::kOk) {
    ServoReply r;
    r.id = id;
    r.link = ping.link;
    return failure(bus, r);
  }
  const auto* m = p::find_model(ping.model);
  if (m == nullptr)
    return error(K::kBus,
                 "ID " + std::to_string(id) + " is model " + std::to_string(ping.model) +
                     ", which has no control table here (known: XM540-W270, XM430-W350, "
                     "XL430-W250)",
                 id);
  return m;
}

std::int64_t decode(const p::RegisterInfo& reg, std::span<const std::uint8_t> bytes) {
  return reg.is_signed ? std::int64_t{p::get_le_signed(bytes)} : std::int64_t{p::get_le(bytes)};
}

std::string format_si(const p::RegisterInfo& reg, std::int64_t raw) {
  if (reg.unit == p::Unit::kNone) return "";
  std::ostringstream s;
  s.precision(4);
  s << std::fixed << p::to_si(reg.unit, raw) << " " << p::si_symbol(reg.unit);
  return s.str();
}

Result<std::int64_t> parse_value(const p::RegisterInfo& reg, const std::string& text, bool si) {
  const std::string what = "'" + text + "' for " + std::string(reg.name);
  if (text.empty()) return error(K::kBadValue, "an empty value for " + std::string(reg.name));
  // strtod / strtoll skip leading blanks and take a '+'; a typed value has neither.
  if (text.front() != '-' && text.front() != '.' &&
      !std::isdigit(static_cast<unsigned char>(text.front())))
    return error(K::kBadValue, what + " is not a number");
  char* end = nullptr;
  errno = 0;
  if (si) {
    if (reg.unit == p::Unit::kNone)
      return error(K::kBadValue, std::string(reg.name) + " has no SI unit; give its raw value");
    const double v = std::strtod(text.c_str(), &end);
    if (end != text.c_str() + text.size() || errno == ERANGE || !std::isfinite(v) ||
        std::fabs(v) > 1e9)
      return error(K::kBadValue, what + " is not a finite number (in " +
                                     std::string(p::si_symbol(reg.unit)) + ")");
    return p::from_si(reg.unit, v);
  }
  // Base 10, or 16 with 0x; never octal (a leading 0 is a decimal here).
  const bool hex_form = text.size() > 2 && (text.rfind("0x", 0) == 0 || text.rfind("0X", 0) == 0);
  const bool negative_hex = text.rfind("-0x", 0) == 0 || text.rfind("-0X", 0) == 0;
  const long long v = std::strtoll(text.c_str(), &end, hex_form || negative_hex ? 16 : 10);
  if (end != text.c_str() + text.size() || errno == ERANGE)
    return error(K::kBadValue, what +
                                   " is not a whole number (raw register values are integers, "
                                   "decimal or 0x..; SI values are given as such)");
  return static_cast<std::int64_t>(v);
}

Result<std::vector<RegisterValue>> read_registers(DxlBus& bus, const p::ModelInfo& model,
                                                  std::uint8_t id,
                                                  std::span<const std::string> names) {
  std::vector<RegisterValue> out;
  for (const auto& name : names) {
    const auto ref = p::find_register(model, name);
    if (!ref)
      return error(K::kUnknownRegister, std::string(model.name) + " has no register '" + name + "'",
                   id, name);
    const auto r = bus.read(id, ref->address, ref->info->size);
    if (!r.ok()) return failure(bus, r);
    out.push_back({name, ref->info, decode(*ref->info, r.data)});
  }
  return out;
}

Result<std::vector<RegisterValue>> dump(DxlBus& bus, const p::ModelInfo& model, std::uint8_t id) {
  const auto all = bus.read(id, 0, 148);
  if (!all.ok()) return failure(bus, all);
  const std::vector<std::uint8_t> mem(all.data.begin(), all.data.end());
  std::vector<RegisterValue> out;
  for (const auto& r : model.registers) {
    if (r.address + r.size > mem.size() || r.count > 1) continue;
    out.push_back({std::string(r.name), &r,
                   decode(r, std::span<const std::uint8_t>(mem).subspan(r.address, r.size))});
  }
  return out;
}

Result<p::RegisterRef> resolve_register(const p::ModelInfo& model,
                                        std::string_view name_or_address) {
  if (const auto ref = p::find_register(model, name_or_address)) return *ref;
  // An address: whole decimal or 0x digits and nothing else.
  const std::string text(name_or_address);
  const bool hex = text.size() > 2 && (text.rfind("0x", 0) == 0 || text.rfind("0X", 0) == 0);
  const bool digits =
      !text.empty() && text.find_first_not_of(hex ? "0123456789abcdefABCDEF" : "0123456789",
                                              hex ? 2 : 0) == std::string::npos;
  if (digits && text.size() <= 8) {
    const long address = std::strtol(text.c_str(), nullptr, hex ? 16 : 10);
    if (const auto ref = p::register_at(model, static_cast<std::uint16_t>(address));
        ref && address <= 0xFFFF)
      return *ref;
    return error(K::kUnknownAddress,
                 std::string(model.name) + " has no register at address " + text, 0, text);
  }
  return error(K::kUnknownRegister, std::string(model.name) + " has no register '" + text + "'", 0,
               text);
}

const char* safety_register_role(const p::RegisterInfo& reg) noexcept {
  switch (reg.address) {
    case p::reg::kId:
      return "the servo's ID (two servos on one ID garble every reply)";
    case p::reg::kBaudRate:
      return "the bus speed (a servo at another baud drops off the bus)";
    case p::reg::kDriveMode:
      return "the direction and profile the joint map's calibration assumes";
    case p::reg::kOperatingMode:
      return "the control mode the arm's driver sets and expects";
    case p::reg::kSecondaryId:
      return "the shadow servo's pairing with its master";
    case 13:  // Protocol Type
      return "the protocol (a servo on Protocol 1.0 no longer answers this stack)";
    case p::reg::kHomingOffset:
      return "the zero the calibration's offsets are measured from";
    case 31:  // Temperature Limit
    case 32:  // Max Voltage Limit
    case 34:  // Min Voltage Limit
    case 36:  // PWM Limit
    case p::reg::kCurrentLimit:
    case 40:  // Acceleration Limit (older tables)
    case p::reg::kVelocityLimit:
    case p::reg::kMaxPositionLimit:
    case p::reg::kMinPositionLimit:
      return "a limit the servo enforces below the host's safety envelope";
    default:
      return nullptr;
  }
}

namespace {

// The checked write behind write_register, set_id and set_baud.
Result<WriteReport> write_checked(DxlBus& bus, const p::ModelInfo& model, std::uint8_t id,
                                  const p::RegisterRef& ref, std::int64_t value) {
  const auto& info = *ref.info;
  const std::string name(info.name);
  if (!info.writable()) return error(K::kReadOnly, name + " is read-only", id, name);
  if (!p::value_in_range(model, info, value))
    return error(K::kOutOfRange,
                 std::to_string(value) + " is out of range for " + name + " (" +
                     std::to_string(info.min) + ".." + std::to_string(info.max) + ")",
                 id, name);
  if (info.area == p::Area::kEeprom) {
    const auto t = bus.read(id, p::reg::kTorqueEnable, 1);
    if (!t.ok()) return failure(bus, t);
    if (t.data[0] != 0)
      return error(K::kTorqueOn,
                   name + " is in EEPROM and ID " + std::to_string(id) +
                       " has torque on; turn its torque_enable to 0 first",
                   id, name);
  }
  WriteReport report;
  report.value = value;
  if (const auto old = bus.read(id, ref.address, info.size); old.ok())
    report.old = decode(info, old.data);
  const auto r = bus.write_value(id, ref.address, info.size, static_cast<std::int32_t>(value));
  if (!r.ok()) return failure(bus, r);
  return report;
}

Result<WriteReport> write_named(DxlBus& bus, const p::ModelInfo& model, std::uint8_t id,
                                std::string_view name, std::int64_t value) {
  const auto ref = resolve_register(model, name);
  if (!ref) return unexpected(ref.error());
  return write_checked(bus, model, id, *ref, value);
}

}  // namespace

Result<WriteReport> write_register(DxlBus& bus, const p::ModelInfo& model, std::uint8_t id,
                                   const std::string& name, std::int64_t value,
                                   WriteOptions options) {
  const auto ref = resolve_register(model, name);
  if (!ref) return unexpected(ref.error());
  const std::uint16_t address = ref->info->address;
  const std::string canonical(ref->info->name);
  if (address == p::reg::kId || address == p::reg::kBaudRate) {
    auto e = error(K::kCheckedMove,
                   canonical + " is changed only by its checked move, which makes sure the servo " +
                       (address == p::reg::kId ? "takes a free ID and answers there"
                                               : "answers at the new rate"),
                   id, canonical);
    e.error.value = value;
    return e;
  }
  if (const char* role = safety_register_role(*ref->info); role && !options.override_safety) {
    auto e = error(K::kSafetyRegister,
                   canonical + " is " + role +
                       "; bring-up and calibration set it, and a write of it needs the safety "
                       "override: nothing then checks the arm still matches its calibration and "
                       "limits",
                   id, canonical);
    e.error.detail = role;
    e.error.value = value;
    return e;
  }
  return write_checked(bus, model, id, *ref, value);
}

Result<WriteReport> set_id(DxlBus& bus, std::uint8_t id, int new_id) {
  if (new_id < 0 || new_id > p::kMaxId)
    return error(K::kBadValue, "a new ID must be 0..252, not " + std::to_string(new_id), id, "id");
  auto model = probe_model(bus, id);
  if (!model) return unexpected(model.error());
  if (new_id == id) return WriteReport{id, id};
  const auto target = static_cast<std::uint8_t>(new_id);
  if (bus.ping(target).link == LinkStatus::kOk)
    return error(K::kIdTaken,
                 "ID " + std::to_string(new_id) +
                     " is already taken on this bus; two servos with one ID garble every reply. "
                     "Pick another or move that one first",
                 id, "id");
  auto report = write_named(bus, **model, id, "id", new_id);
  if (!report) return report;
  if (bus.ping(target).link != LinkStatus::kOk)
    return error(K::kNoAnswer, "the servo did not answer at its new ID " + std::to_string(new_id),
                 target);
  return report;
}

Result<WriteReport> set_baud(DxlBus& bus, std::uint8_t id, std::uint32_t new_baud) {
  const auto reg_value = p::register_from_baud(new_baud);
  if (!reg_value)
    return error(K::kBadValue, std::to_string(new_baud) + " is not a Dynamixel baud rate", id,
                 "baud_rate");
  auto model = probe_model(bus, id);
  if (!model) return unexpected(model.error());
  auto report = write_named(bus, **model, id, "baud_rate", *reg_value);
  if (!report) return report;
  if (bus.set_baud(new_baud) != PortErrorKind::kNone)
    return error(
        K::kBus,
        "the servo moved to " + std::to_string(new_baud) + " bps but the port cannot follow", id);
  if (bus.ping(id).link != LinkStatus::kOk)
    return error(K::kNoAnswer, "no answer at " + std::to_string(new_baud) + " bps after the change",
                 id);
  return report;
}

Result<WriteReport> set_return_delay(DxlBus& bus, std::uint8_t id, int us) {
  if (us < 0 || us > 508 || us % 2 != 0)
    return error(K::kBadValue,
                 "a Return Delay Time must be an even number of microseconds, 0..508, not " +
                     std::to_string(us),
                 id, "return_delay_time");
  auto model = probe_model(bus, id);
  if (!model) return unexpected(model.error());
  return write_named(bus, **model, id, "return_delay_time", us / 2);
}

Result<Done> move_servo(DxlBus& bus, ServoAddress from, ServoAddress to, std::uint16_t model,
                        int return_delay_register, const std::function<bool()>& stop) {
  const auto stopped = [&] { return stop && stop(); };
  const auto to_baud_reg = p::register_from_baud(to.baud);
  if (!to_baud_reg)
    return error(K::kBadValue, std::to_string(to.baud) + " is not a Dynamixel baud rate", from.id);
  if (bus.set_baud(from.baud) != PortErrorKind::kNone)
    return error(K::kBus,
                 bus.port().path() + " cannot run at " + std::to_string(from.baud) + " bps");
  if (to.id != from.id && bus.ping(to.id).link == LinkStatus::kOk)
    return error(K::kIdTaken,
                 "ID " + std::to_string(to.id) + " is taken at " + std::to_string(from.baud) +
                     " bps too; move that servo first",
                 from.id, "id");
  // Torque off and the Return Delay Time at the old ID, each read back: EEPROM writes need the
  // torque off, and a servo that did not take a value is found here, not after the ID moved.
  const auto write_and_check = [&](std::uint16_t address, int value,
                                   const char* name) -> Result<Done> {
    if (stopped()) return error(K::kStopped, "stopped before writing " + std::string(name));
    const auto w = bus.write_value(from.id, address, 1, value);
    if (!w.ok()) return failure(bus, w);
    const auto r = bus.read(from.id, address, 1);
    if (!r.ok()) return failure(bus, r);
    if (r.data[0] != value)
      return error(K::kBus,
                   "ID " + std::to_string(from.id) + ": " + name + " did not take the new value",
                   from.id, name);
    return Done{};
  };
  if (auto r = write_and_check(p::reg::kTorqueEnable, 0, "torque_enable"); !r) return r;
  if (return_delay_register >= 0)
    if (auto r =
            write_and_check(p::reg::kReturnDelayTime, return_delay_register, "return_delay_time");
        !r)
      return r;
  if (to.id != from.id) {
    if (stopped()) return error(K::kStopped, "stopped before writing the ID");
    const auto w = bus.write_value(from.id, p::reg::kId, 1, to.id);
    if (!w.link_ok()) return failure(bus, w);  // the reply comes from the new ID or not at all
    if (bus.ping(to.id).link != LinkStatus::kOk)
      return error(K::kNoAnswer, "the servo did not answer at its new ID " + std::to_string(to.id),
                   to.id);
  }
  if (stopped()) return error(K::kStopped, "stopped before writing the baud rate");
  const auto wb = bus.write_value(to.id, p::reg::kBaudRate, 1, *to_baud_reg);
  if (wb.link == LinkStatus::kPortLost) return failure(bus, wb);
  if (bus.set_baud(to.baud) != PortErrorKind::kNone)
    return error(
        K::kBus,
        "the servo moved to " + std::to_string(to.baud) + " bps but the port cannot follow", to.id);
  const auto ping = bus.ping(to.id);
  if (ping.link != LinkStatus::kOk || ping.model != model)
    return error(K::kNoAnswer,
                 "ID " + std::to_string(to.id) + " does not answer at " + std::to_string(to.baud) +
                     " bps after the change",
                 to.id);
  return Done{};
}

Result<std::chrono::nanoseconds> reboot_and_wait(DxlBus& bus, std::uint8_t id,
                                                 std::chrono::milliseconds timeout) {
  const auto r = bus.reboot(id);
  if (!r.link_ok()) return failure(bus, r);
  // A servo is deaf while it boots: the move is done when it answers again.
  const auto back = bus.wait_until_answers(id, timeout);
  if (!back)
    return error(K::kNoAnswer,
                 "ID " + std::to_string(id) + " rebooted but does not answer " +
                     std::to_string(timeout.count() / 1000) + " s later",
                 id);
  return *back;
}

Monitor::Monitor(std::vector<std::uint8_t> ids, bool fast)
    : state_(ids, p::reg::kPresentCurrent, 21, fast),
      errors_(ids, p::reg::kHardwareErrorStatus, 1, fast),
      samples_(ids.size()) {}

std::span<const ServoSample> Monitor::sample(DxlBus& bus) {
  const auto s = bus.read(state_);
  bus.read(errors_);
  round_trip_ = std::chrono::duration_cast<std::chrono::nanoseconds>(s.elapsed);
  for (std::size_t i = 0; i < samples_.size(); ++i) {
    const auto& r = state_.reply(i);
    auto& out = samples_[i];
    out = ServoSample{};
    out.id = state_.ids()[i];
    out.link = r.link;
    if (r.link_ok()) {
      out.position = state_.value(i, p::reg::kPresentPosition, 4);
      out.current = state_.value(i, p::reg::kPresentCurrent, 2);
      out.velocity = state_.value(i, p::reg::kPresentVelocity, 4);
      out.temperature = state_.value(i, p::reg::kPresentTemperature, 1);
      out.error = r.error;
    }
    if (errors_.reply(i).link_ok())
      out.hardware_error = errors_.value(i, p::reg::kHardwareErrorStatus, 1);
  }
  return samples_;
}

}  // namespace avaloha::hal::maintenance
