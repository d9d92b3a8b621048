// `avaloha dxl` on one servo: ping, registers by name (read, write, dump), ID / baud /
// return-delay moves and reboot, each a call of hal/servo_maintenance.hpp and its printout.
#include <iomanip>
#include <iostream>

#include "dxl_command.hpp"

namespace avaloha::cli::dxl {

namespace p = avaloha::protocol;
namespace t = avaloha::hal::maintenance;
using json = nlohmann::json;

int fail(const t::MaintenanceError& e, const BusOptions& o) {
  using K = t::MaintenanceError::Kind;
  const std::string id = std::to_string(e.id);
  std::string text = e.message;
  switch (e.kind) {
    case K::kUnknownRegister:
      text += " (avaloha dxl dump lists them)";
      break;
    case K::kUnknownAddress:
      text += " (avaloha dxl dump lists them with their addresses)";
      break;
    case K::kTorqueOn:
      text += ": avaloha dxl write --port " + o.port + " --id " + id + " torque_enable 0";
      break;
    case K::kCheckedMove:
      text = e.subject == "id" ? "the ID is changed with avaloha dxl set-id --id " + id +
                                     " --new-id " + std::to_string(e.value) +
                                     ", which checks the new ID is free and that the servo "
                                     "answers there"
                               : "the baud rate is changed with avaloha dxl set-baud --id " + id +
                                     " --new-baud BPS, which checks the servo answers at the "
                                     "new rate";
      break;
    case K::kSafetyRegister:
      text = e.subject + " is " + e.detail +
             "; bring-up and calibration set it (avaloha bringup). To write it anyway, add "
             "--override-safety-register: nothing then checks the arm still matches its "
             "calibration and limits";
      break;
    default:
      break;
  }
  std::cerr << "avaloha: " << text << "\n";
  return e.bad_input() ? 2 : 1;
}

std::string warning_text(const t::ScanWarning& w) {
  using W = t::ScanWarning::Kind;
  switch (w.kind) {
    case W::kFactorySettings:
      return w.message + " (avaloha dxl set-id / set-baud)";
    case W::kReturnDelay:
      return w.message + " (avaloha dxl set-rdt --us 0)";
    case W::kHardwareError:
      return w.message + " (avaloha dxl reboot)";
    default:
      return w.message;
  }
}

int cmd_ping(BusOptions& o, std::uint8_t id) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto r = bus->ping(id);
  if (r.link != hal::LinkStatus::kOk) {
    hal::ServoReply s;
    s.id = id;
    s.link = r.link;
    std::cerr << "avaloha: " << describe_failure(s, o.baud) << "\n";
    return 1;
  }
  if (o.json) {
    print_json({{"id", id},
                {"model", r.model},
                {"model_name", t::model_name(r.model)},
                {"firmware", r.firmware},
                {"error", r.error}});
  } else {
    std::cout << "ID " << int{id} << ": " << t::model_name(r.model) << " (model " << r.model
              << "), firmware " << int{r.firmware} << "\n";
  }
  return 0;
}

json value_json(const t::RegisterValue& v) {
  return {{"raw", v.raw},
          {"si", p::to_si(v.info->unit, v.raw)},
          {"unit", std::string(p::si_symbol(v.info->unit))}};
}

int cmd_read(BusOptions& o, std::uint8_t id, const std::vector<std::string>& names) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto model = t::probe_model(*bus, id);
  if (!model) return fail(model.error(), o);
  const auto values = t::read_registers(*bus, **model, id, names);
  if (!values) return fail(values.error(), o);
  json out = json::object();
  for (const auto& v : *values) {
    out[v.name] = value_json(v);
    if (!o.json) {
      const auto si = t::format_si(*v.info, v.raw);
      std::cout << v.name << " = " << v.raw << (si.empty() ? "" : "  (" + si + ")") << "\n";
    }
  }
  if (o.json) print_json(out);
  return 0;
}

// Prints "ID 1 goal_position: 2048 -> 2374" (the old value when it could be read).
int report_write(const BusOptions& o, std::uint8_t id, const std::string& name,
                 const t::Result<t::WriteReport>& r) {
  if (!r) return fail(r.error(), o);
  if (o.json) {
    print_json({{"id", id},
                {"register", name},
                {"old", r->old ? json(*r->old) : json()},
                {"value", r->value}});
  } else {
    std::cout << "ID " << int{id} << " " << name << ": " << (r->old ? std::to_string(*r->old) : "?")
              << " -> " << r->value << "\n";
  }
  return 0;
}

int cmd_write(BusOptions& o, std::uint8_t id, const std::string& name, const std::string& value,
              bool si, bool override_safety) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  auto model = t::probe_model(*bus, id);
  if (!model) return fail(model.error(), o);
  // The register as the model names it: every spelling and address form, then the checks.
  const auto ref = t::resolve_register(**model, name);
  if (!ref) return fail(ref.error(), o);
  const auto raw = t::parse_value(*ref->info, value, si);
  if (!raw) return fail(raw.error(), o);
  const std::string canonical(ref->info->name);
  return report_write(o, id, canonical,
                      t::write_register(*bus, **model, id, canonical, raw.value(),
                                        t::WriteOptions{override_safety}));
}

int cmd_dump(BusOptions& o, std::uint8_t id) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  auto model = t::probe_model(*bus, id);
  if (!model) return fail(model.error(), o);
  const auto values = t::dump(*bus, **model, id);
  if (!values) return fail(values.error(), o);
  json out = json::array();
  if (!o.json) {
    std::cout << (*model)->name << " ID " << int{id} << "\n"
              << "addr size area   access name                         value       SI\n";
  }
  for (const auto& v : *values) {
    const auto& r = *v.info;
    const char* area = r.area == p::Area::kEeprom ? "eeprom" : "ram";
    json j = value_json(v);
    j["name"] = v.name;
    j["address"] = r.address;
    j["size"] = r.size;
    j["area"] = area;
    j["access"] = r.writable() ? "rw" : "r";
    j["value"] = v.raw;
    out.push_back(j);
    if (!o.json) {
      std::cout << std::left << std::setw(5) << r.address << std::setw(5) << int{r.size}
                << std::setw(7) << (r.area == p::Area::kEeprom ? "EEPROM" : "RAM") << std::setw(7)
                << (r.writable() ? "RW" : "R") << std::setw(29) << r.name << std::setw(12) << v.raw
                << t::format_si(r, v.raw) << "\n";
    }
  }
  if (o.json) print_json({{"id", id}, {"model", std::string((*model)->name)}, {"registers", out}});
  return 0;
}

int cmd_set_id(BusOptions& o, std::uint8_t id, int new_id) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const int rc = report_write(o, id, "id", t::set_id(*bus, id, new_id));
  if (rc == 0 && !o.json) std::cout << "ID " << int{id} << " is now ID " << new_id << "\n";
  return rc;
}

int cmd_set_baud(BusOptions& o, std::uint8_t id, std::uint32_t new_baud) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const int rc = report_write(o, id, "baud_rate", t::set_baud(*bus, id, new_baud));
  if (rc == 0 && !o.json) std::cout << "ID " << int{id} << " now talks at " << new_baud << " bps\n";
  return rc;
}

int cmd_set_rdt(BusOptions& o, std::uint8_t id, int us) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  return report_write(o, id, "return_delay_time", t::set_return_delay(*bus, id, us));
}

int cmd_reboot(BusOptions& o, std::uint8_t id) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto back = t::reboot_and_wait(*bus, id);
  if (!back) return fail(back.error(), o);
  const double s = std::chrono::duration<double>(*back).count();
  if (o.json)
    std::cout << nlohmann::json({{"id", id}, {"rebooted", true}, {"answers_after_s", s}}).dump()
              << "\n";
  else
    std::cout << "ID " << int{id} << " rebooted (torque is off); answers again after " << s
              << " s\n";
  return 0;
}

}  // namespace avaloha::cli::dxl
