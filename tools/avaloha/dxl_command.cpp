// `avaloha dxl`: the bus tool for bring-up (scan, ping, registers by name, ID/baud changes,
// reboot, live monitor).
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>
#include <thread>

#include "common.hpp"
#include "protocol/arm_layout.hpp"

namespace avaloha::cli {
namespace {

namespace p = avaloha::protocol;
using json = nlohmann::json;

volatile std::sig_atomic_t g_interrupted = 0;
void on_sigint(int) {
  g_interrupted = 1;
}

struct Found {
  std::uint8_t id;
  std::uint32_t baud;
  std::uint16_t model;
  std::uint8_t firmware;
  int drive_mode = -1, operating_mode = -1, secondary_id = -1, return_delay = -1;
  int torque = -1, hardware_error = -1;
};

std::string model_name(std::uint16_t number) {
  const auto* m = p::find_model(number);
  return m ? std::string(m->name) : "model " + std::to_string(number);
}

// The layouts every found servo of one baud rate fits, and how well.
json match_layouts(const std::vector<Found>& found, std::uint32_t baud) {
  json out = json::array();
  for (const auto& layout : p::all_layouts()) {
    std::size_t hit = 0;
    for (const auto& slot : layout.servos) {
      for (const auto& f : found) {
        if (f.baud == baud && f.id == slot.id && f.model == slot.model) ++hit;
      }
    }
    std::size_t at_baud = 0;
    for (const auto& f : found)
      at_baud += f.baud == baud;
    if (hit == layout.servos.size() && at_baud == hit) {
      out.push_back(
          {{"layout", std::string(layout.name)}, {"description", std::string(layout.description)}});
    }
  }
  return out;
}

int cmd_scan(BusOptions& o, const std::string& ids_spec, const std::string& bauds_spec,
             const std::string& layout_name) {
  const auto ids = parse_ids(ids_spec);
  const auto bauds = parse_bauds(bauds_spec);
  const p::ArmLayout* label = layout_name.empty() ? nullptr : p::find_layout(layout_name);
  if (!layout_name.empty() && label == nullptr) {
    std::cerr << "avaloha: unknown layout '" << layout_name
              << "' (vx300s, wx250s, av7, three_arms)\n";
    return 2;
  }
  o.baud = bauds.front();
  auto bus = open_bus(o);
  if (!bus) return 2;
  // Unknown servos may still have the factory Return Delay Time of 500 us.
  bus->timing().return_delay = std::chrono::microseconds(508);
  std::vector<Found> found;
  for (const auto baud : bauds) {
    if (bus->set_baud(baud) != hal::PortErrorKind::kNone) {
      std::cerr << "warning: " << o.port << " refused " << baud << " bps; skipped\n";
      continue;
    }
    if (!o.json) std::cerr << "scanning " << ids.size() << " IDs at " << baud << " bps...\n";
    for (const auto id : ids) {
      const auto ping = bus->ping(id);
      if (ping.link == hal::LinkStatus::kPortLost) {
        std::cerr << "avaloha: " << o.port << ": the adapter went away during the scan\n";
        return 1;
      }
      if (ping.link != hal::LinkStatus::kOk) continue;
      Found f{id, baud, ping.model, ping.firmware};
      const auto eeprom = bus->read(id, p::reg::kId, 6);
      if (eeprom.ok() && eeprom.data.size() == 6) {
        f.return_delay = eeprom.data[2];
        f.drive_mode = eeprom.data[3];
        f.operating_mode = eeprom.data[4];
        f.secondary_id = eeprom.data[5];
      }
      const auto t = bus->read(id, p::reg::kTorqueEnable, 1);
      if (t.ok()) f.torque = t.data[0];
      const auto h = bus->read(id, p::reg::kHardwareErrorStatus, 1);
      if (h.ok()) f.hardware_error = h.data[0];
      found.push_back(f);
    }
  }
  json j;
  j["port"] = o.port;
  j["servos"] = json::array();
  std::vector<std::string> warnings;
  for (const auto& f : found) {
    std::string joint;
    if (label) {
      if (const auto* s = p::find_slot(*label, f.id)) joint = std::string(s->joint);
    } else {
      for (const auto& l : p::all_layouts()) {
        const auto* s = p::find_slot(l, f.id);
        if (s && s->model == f.model && l.name != "three_arms" && joint.empty())
          joint = std::string(s->joint);
      }
    }
    j["servos"].push_back({{"id", f.id},
                           {"baud", f.baud},
                           {"model", f.model},
                           {"model_name", model_name(f.model)},
                           {"firmware", f.firmware},
                           {"joint", joint},
                           {"drive_mode", f.drive_mode},
                           {"operating_mode", f.operating_mode},
                           {"secondary_id", f.secondary_id},
                           {"return_delay", f.return_delay},
                           {"torque", f.torque},
                           {"hardware_error", f.hardware_error}});
    if (f.id == p::kFactoryId && f.baud == p::kFactoryBaud) {
      warnings.push_back(
          "ID 1 at 57600 bps looks like a replacement servo at factory settings; "
          "give it its ID and 1 Mbps (avaloha dxl set-id / set-baud)");
    }
    if (f.return_delay > 0) {
      warnings.push_back("ID " + std::to_string(f.id) + " has a Return Delay Time of " +
                         std::to_string(2 * f.return_delay) +
                         " us; each sync read pays it per servo (avaloha dxl set-rdt --us 0)");
    }
    if (f.hardware_error > 0) {
      warnings.push_back("ID " + std::to_string(f.id) + " reports hardware error 0x" + [&] {
        std::ostringstream s;
        s << std::hex << f.hardware_error;
        return s.str();
      }() + "; reboot it (avaloha dxl reboot)");
    }
  }
  json layouts = json::array();
  for (const auto baud : bauds) {
    for (auto& m : match_layouts(found, baud)) {
      m["baud"] = baud;
      layouts.push_back(m);
    }
  }
  j["layouts"] = layouts;
  j["warnings"] = warnings;
  if (o.json) {
    print_json(j);
  } else {
    std::cout
        << "ID  baud     model        fw  joint             drive op  2nd-ID rdt  torque hw-err\n";
    for (const auto& s : j["servos"]) {
      std::cout << std::left << std::setw(4) << s["id"].get<int>() << std::setw(9)
                << s["baud"].get<std::uint32_t>() << std::setw(13)
                << s["model_name"].get<std::string>() << std::setw(4) << s["firmware"].get<int>()
                << std::setw(18) << s["joint"].get<std::string>() << std::setw(6)
                << s["drive_mode"].get<int>() << std::setw(4) << s["operating_mode"].get<int>()
                << std::setw(7) << s["secondary_id"].get<int>() << std::setw(5)
                << s["return_delay"].get<int>() << std::setw(7) << s["torque"].get<int>()
                << s["hardware_error"].get<int>() << "\n";
    }
    std::cout << found.size() << " servo(s) on " << o.port << "\n";
    for (const auto& l : layouts) {
      std::cout << "matches " << l["layout"].get<std::string>() << " at "
                << l["baud"].get<std::uint32_t>() << " bps: " << l["description"].get<std::string>()
                << "\n";
    }
    if (found.empty()) {
      std::cout << "no servo answered: check power (12 V), the cable, and try --bauds all\n";
    }
    for (const auto& w : warnings)
      std::cout << "warning: " << w << "\n";
  }
  return found.empty() ? 1 : 0;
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
                {"model_name", model_name(r.model)},
                {"firmware", r.firmware},
                {"error", r.error}});
  } else {
    std::cout << "ID " << int{id} << ": " << model_name(r.model) << " (model " << r.model
              << "), firmware " << int{r.firmware} << "\n";
  }
  return 0;
}

int cmd_read(BusOptions& o, std::uint8_t id, const std::vector<std::string>& names) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto* model = probe_model(*bus, id);
  if (!model) return 1;
  json out = json::object();
  for (const auto& name : names) {
    const auto ref = p::find_register(*model, name);
    if (!ref) {
      std::cerr << "avaloha: " << model->name << " has no register '" << name
                << "' (avaloha dxl dump lists them)\n";
      return 2;
    }
    const auto r = bus->read(id, ref->address, ref->info->size);
    if (!r.ok()) {
      std::cerr << "avaloha: " << describe_failure(r, o.baud) << "\n";
      return 1;
    }
    const auto v = decode(*ref->info, r.data);
    out[name] = {{"raw", v},
                 {"si", p::to_si(ref->info->unit, v)},
                 {"unit", std::string(p::si_symbol(ref->info->unit))}};
    if (!o.json) {
      std::cout << name << " = " << v;
      const auto si = format_si(*ref->info, v);
      if (!si.empty()) std::cout << "  (" << si << ")";
      std::cout << "\n";
    }
  }
  if (o.json) print_json(out);
  return 0;
}

// Writes one register after showing old -> new; refuses EEPROM writes with torque on.
int write_register(hal::DxlBus& bus, const p::ModelInfo& model, std::uint8_t id,
                   const std::string& name, std::int64_t value, bool quiet) {
  const auto ref = p::find_register(model, name);
  if (!ref) {
    std::cerr << "avaloha: " << model.name << " has no register '" << name << "'\n";
    return 2;
  }
  const auto& info = *ref->info;
  if (!info.writable()) {
    std::cerr << "avaloha: " << name << " is read-only\n";
    return 2;
  }
  if (!p::value_in_range(model, info, value)) {
    std::cerr << "avaloha: " << value << " is out of range for " << name << " (" << info.min << ".."
              << info.max << ")\n";
    return 2;
  }
  if (info.area == p::Area::kEeprom) {
    const auto t = bus.read(id, p::reg::kTorqueEnable, 1);
    if (t.ok() && t.data[0] != 0) {
      std::cerr << "avaloha: " << name << " is in EEPROM and ID " << int{id}
                << " has torque on; turn it off first: avaloha dxl write --port "
                << bus.port().path() << " --id " << int{id} << " torque_enable 0\n";
      return 1;
    }
  }
  const auto old = bus.read(id, ref->address, info.size);
  if (!quiet && old.ok()) {
    std::cout << "ID " << int{id} << " " << name << ": " << decode(info, old.data) << " -> "
              << value << "\n";
  }
  const auto r = bus.write_value(id, ref->address, info.size, static_cast<std::int32_t>(value));
  if (!r.ok()) {
    std::cerr << "avaloha: " << describe_failure(r, bus.baud()) << "\n";
    return 1;
  }
  return 0;
}

int cmd_write(BusOptions& o, std::uint8_t id, const std::string& name, const std::string& value,
              bool si) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto* model = probe_model(*bus, id);
  if (!model) return 1;
  const auto ref = p::find_register(*model, name);
  if (!ref) {
    std::cerr << "avaloha: " << model->name << " has no register '" << name << "'\n";
    return 2;
  }
  std::int64_t raw = 0;
  try {
    raw = si ? p::from_si(ref->info->unit, std::stod(value)) : std::stoll(value, nullptr, 0);
  } catch (const std::exception&) {
    std::cerr << "avaloha: '" << value << "' is not a number\n";
    return 2;
  }
  return write_register(*bus, *model, id, name, raw, o.json);
}

int cmd_dump(BusOptions& o, std::uint8_t id) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto* model = probe_model(*bus, id);
  if (!model) return 1;
  const auto all = bus->read(id, 0, 148);  // EEPROM and the RAM registers people look at
  if (!all.ok()) {
    std::cerr << "avaloha: " << describe_failure(all, o.baud) << "\n";
    return 1;
  }
  std::vector<std::uint8_t> mem(all.data.begin(), all.data.end());
  json out = json::array();
  if (!o.json) {
    std::cout << model->name << " ID " << int{id} << "\n"
              << "addr size area   access name                         value       SI\n";
  }
  for (const auto& r : model->registers) {
    if (r.address + r.size > mem.size() || r.count > 1) continue;
    const auto v = decode(r, std::span<const std::uint8_t>(mem).subspan(r.address, r.size));
    out.push_back({{"name", std::string(r.name)},
                   {"address", r.address},
                   {"size", r.size},
                   {"area", r.area == p::Area::kEeprom ? "eeprom" : "ram"},
                   {"access", r.writable() ? "rw" : "r"},
                   {"value", v},
                   {"si", p::to_si(r.unit, v)},
                   {"unit", std::string(p::si_symbol(r.unit))}});
    if (!o.json) {
      std::cout << std::left << std::setw(5) << r.address << std::setw(5) << int{r.size}
                << std::setw(7) << (r.area == p::Area::kEeprom ? "EEPROM" : "RAM") << std::setw(7)
                << (r.writable() ? "RW" : "R") << std::setw(29) << r.name << std::setw(12) << v
                << format_si(r, v) << "\n";
    }
  }
  if (o.json) print_json({{"id", id}, {"model", std::string(model->name)}, {"registers", out}});
  return 0;
}

int cmd_set_id(BusOptions& o, std::uint8_t id, int new_id) {
  if (new_id < 0 || new_id > p::kMaxId) {
    std::cerr << "avaloha: --new-id must be 0..252\n";
    return 2;
  }
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto* model = probe_model(*bus, id);
  if (!model) return 1;
  if (new_id == id) return 0;
  if (bus->ping(static_cast<std::uint8_t>(new_id)).link == hal::LinkStatus::kOk) {
    std::cerr << "avaloha: ID " << new_id
              << " is already taken on this bus; two servos with one "
                 "ID garble every reply. Pick another or move that one first.\n";
    return 1;
  }
  if (const int rc = write_register(*bus, *model, id, "id", new_id, o.json); rc != 0) return rc;
  const auto check = bus->ping(static_cast<std::uint8_t>(new_id));
  if (check.link != hal::LinkStatus::kOk) {
    std::cerr << "avaloha: the servo did not answer at its new ID " << new_id << "\n";
    return 1;
  }
  if (!o.json) std::cout << "ID " << int{id} << " is now ID " << new_id << "\n";
  return 0;
}

int cmd_set_baud(BusOptions& o, std::uint8_t id, std::uint32_t new_baud) {
  const auto reg_value = p::register_from_baud(new_baud);
  if (!reg_value) {
    std::cerr << "avaloha: " << new_baud << " is not a Dynamixel baud rate\n";
    return 2;
  }
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto* model = probe_model(*bus, id);
  if (!model) return 1;
  if (const int rc = write_register(*bus, *model, id, "baud_rate", *reg_value, o.json); rc != 0)
    return rc;
  if (bus->set_baud(new_baud) != hal::PortErrorKind::kNone) {
    std::cerr << "avaloha: the servo moved to " << new_baud << " bps but the port cannot follow\n";
    return 1;
  }
  if (bus->ping(id).link != hal::LinkStatus::kOk) {
    std::cerr << "avaloha: no answer at " << new_baud << " bps after the change\n";
    return 1;
  }
  if (!o.json) std::cout << "ID " << int{id} << " now talks at " << new_baud << " bps\n";
  return 0;
}

int cmd_set_rdt(BusOptions& o, std::uint8_t id, int us) {
  if (us < 0 || us > 508 || us % 2 != 0) {
    std::cerr << "avaloha: --us must be an even number of microseconds, 0..508\n";
    return 2;
  }
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto* model = probe_model(*bus, id);
  if (!model) return 1;
  return write_register(*bus, *model, id, "return_delay_time", us / 2, o.json);
}

int cmd_reboot(BusOptions& o, std::uint8_t id) {
  auto bus = open_bus(o);
  if (!bus) return 2;
  const auto r = bus->reboot(id);
  if (!r.link_ok()) {
    std::cerr << "avaloha: " << describe_failure(r, o.baud) << "\n";
    return 1;
  }
  if (!o.json) std::cout << "ID " << int{id} << " rebooted (torque is off)\n";
  return 0;
}

int cmd_monitor(BusOptions& o, const std::string& ids_spec, double rate, double duration,
                bool fast) {
  const auto ids = parse_ids(ids_spec);
  if (rate <= 0 || rate > 1000) {
    std::cerr << "avaloha: --rate must be in (0, 1000] Hz\n";
    return 2;
  }
  auto bus = open_bus(o);
  if (!bus) return 2;
  // 126..146: current, velocity, position, trajectories, voltage, temperature in one read.
  hal::ReadGroup state(ids, p::reg::kPresentCurrent, 21, fast);
  hal::ReadGroup errors(ids, p::reg::kHardwareErrorStatus, 1, fast);
  std::signal(SIGINT, on_sigint);
  const bool tty = isatty(STDOUT_FILENO) && !o.json;
  const auto period = std::chrono::duration<double>(1.0 / rate);
  const auto start = std::chrono::steady_clock::now();
  auto next = start;
  std::size_t cycles = 0;
  while (!g_interrupted) {
    const auto s = bus->read(state);
    bus->read(errors);
    ++cycles;
    if (o.json) {
      json line = {
          {"t", std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()},
          {"servos", json::array()}};
      for (std::size_t i = 0; i < ids.size(); ++i) {
        const auto& r = state.reply(i);
        json js = {{"id", ids[i]}, {"link", hal::link_status_name(r.link)}};
        if (r.link_ok()) {
          js["position"] = state.value(i, p::reg::kPresentPosition, 4);
          js["current"] = state.value(i, p::reg::kPresentCurrent, 2);
          js["velocity"] = state.value(i, p::reg::kPresentVelocity, 4);
          js["temperature"] = state.value(i, p::reg::kPresentTemperature, 1);
          js["error"] = r.error;
        }
        if (errors.reply(i).link_ok()) js["hardware_error"] = errors.value(i, 70, 1);
        line["servos"].push_back(js);
      }
      std::cout << line.dump() << std::endl;
    } else {
      if (tty) std::cout << "\x1b[H\x1b[2J";
      std::cout << o.port << "  cycle " << cycles << "  round trip "
                << std::chrono::duration<double, std::milli>(s.elapsed).count() << " ms\n"
                << "ID  position  rad      current_mA  vel_rad/s  temp  hw-err  link\n";
      for (std::size_t i = 0; i < ids.size(); ++i) {
        const auto& r = state.reply(i);
        std::cout << std::left << std::setw(4) << int{ids[i]};
        if (r.link_ok()) {
          const auto pos = state.value(i, p::reg::kPresentPosition, 4);
          std::cout << std::setw(10) << pos << std::setw(9) << std::setprecision(3) << std::fixed
                    << p::position_to_rad(pos) << std::setw(12)
                    << p::current_to_ma(state.value(i, p::reg::kPresentCurrent, 2)) << std::setw(11)
                    << p::velocity_to_rad_s(state.value(i, p::reg::kPresentVelocity, 4))
                    << std::setw(6) << state.value(i, p::reg::kPresentTemperature, 1)
                    << std::setw(8) << (errors.reply(i).link_ok() ? errors.value(i, 70, 1) : -1)
                    << "ok\n";
        } else {
          std::cout << std::setw(56) << "" << hal::link_status_name(r.link) << "\n";
        }
        std::cout.unsetf(std::ios::fixed);
      }
      std::cout.flush();
    }
    if (duration > 0 &&
        std::chrono::steady_clock::now() - start >= std::chrono::duration<double>(duration))
      break;
    next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(period);
    std::this_thread::sleep_until(next);
  }
  return 0;
}

}  // namespace

void register_dxl(CLI::App& app) {
  auto* dxl = app.add_subcommand("dxl", "Dynamixel bus tool: scan, registers, IDs, monitor");
  dxl->require_subcommand(1);
  auto o = std::make_shared<BusOptions>();

  auto* scan = dxl->add_subcommand("scan", "find servos across IDs and baud rates");
  auto ids = std::make_shared<std::string>("0-20");
  auto bauds = std::make_shared<std::string>("1000000,57600");
  auto layout = std::make_shared<std::string>();
  add_bus_options(*scan, *o);
  scan->add_option("--ids", *ids, "IDs to ping, e.g. 0-20 or 1,2,4")->capture_default_str();
  scan->add_option("--bauds", *bauds, "rates to try, or 'all'")->capture_default_str();
  scan->add_option("--layout", *layout, "name joints after this layout (vx300s, wx250s, av7)");
  scan->callback([=] { throw CLI::RuntimeError(cmd_scan(*o, *ids, *bauds, *layout)); });

  auto id = std::make_shared<int>(1);
  auto add_id = [&](CLI::App* c) {
    c->add_option("--id", *id, "servo ID")->required()->check(CLI::Range(0, 252));
  };

  auto* ping = dxl->add_subcommand("ping", "ping one servo");
  add_bus_options(*ping, *o);
  add_id(ping);
  ping->callback([=] { throw CLI::RuntimeError(cmd_ping(*o, static_cast<std::uint8_t>(*id))); });

  auto* read = dxl->add_subcommand("read", "read registers by name");
  auto names = std::make_shared<std::vector<std::string>>();
  add_bus_options(*read, *o);
  add_id(read);
  read->add_option("registers", *names, "register names, e.g. present_position")->required();
  read->callback(
      [=] { throw CLI::RuntimeError(cmd_read(*o, static_cast<std::uint8_t>(*id), *names)); });

  auto* write = dxl->add_subcommand("write", "write one register by name (shows old -> new)");
  auto reg = std::make_shared<std::string>();
  auto value = std::make_shared<std::string>();
  auto si = std::make_shared<bool>(false);
  add_bus_options(*write, *o);
  add_id(write);
  write->add_option("register", *reg, "register name")->required();
  write->add_option("value", *value, "raw value (or SI with --si)")->required();
  write->add_flag("--si", *si, "value is in SI units (rad, rad/s, mA, ...)");
  write->callback([=] {
    throw CLI::RuntimeError(cmd_write(*o, static_cast<std::uint8_t>(*id), *reg, *value, *si));
  });

  auto* dump = dxl->add_subcommand("dump", "print the control table of one servo");
  add_bus_options(*dump, *o);
  add_id(dump);
  dump->callback([=] { throw CLI::RuntimeError(cmd_dump(*o, static_cast<std::uint8_t>(*id))); });

  auto* set_id = dxl->add_subcommand("set-id", "give a servo a new ID (checks it is free)");
  auto new_id = std::make_shared<int>(-1);
  add_bus_options(*set_id, *o);
  add_id(set_id);
  set_id->add_option("--new-id", *new_id, "the new ID")->required();
  set_id->callback(
      [=] { throw CLI::RuntimeError(cmd_set_id(*o, static_cast<std::uint8_t>(*id), *new_id)); });

  auto* set_baud = dxl->add_subcommand("set-baud", "move a servo to another baud rate and verify");
  auto new_baud = std::make_shared<std::uint32_t>(0);
  add_bus_options(*set_baud, *o);
  add_id(set_baud);
  set_baud->add_option("--new-baud", *new_baud, "bps, e.g. 1000000")->required();
  set_baud->callback([=] {
    throw CLI::RuntimeError(cmd_set_baud(*o, static_cast<std::uint8_t>(*id), *new_baud));
  });

  auto* set_rdt = dxl->add_subcommand("set-rdt", "set the Return Delay Time");
  auto us = std::make_shared<int>(0);
  add_bus_options(*set_rdt, *o);
  add_id(set_rdt);
  set_rdt->add_option("--us", *us, "microseconds (even, 0..508; 0 is what the arms use)")
      ->required();
  set_rdt->callback(
      [=] { throw CLI::RuntimeError(cmd_set_rdt(*o, static_cast<std::uint8_t>(*id), *us)); });

  auto* reboot = dxl->add_subcommand("reboot", "reboot a servo (clears a hardware-error shutdown)");
  add_bus_options(*reboot, *o);
  add_id(reboot);
  reboot->callback(
      [=] { throw CLI::RuntimeError(cmd_reboot(*o, static_cast<std::uint8_t>(*id))); });

  auto* monitor = dxl->add_subcommand("monitor", "live positions, currents, temperatures, errors");
  auto mids = std::make_shared<std::string>("1-9");
  auto rate = std::make_shared<double>(10.0);
  auto duration = std::make_shared<double>(0.0);
  auto fast = std::make_shared<bool>(false);
  add_bus_options(*monitor, *o);
  monitor->add_option("--ids", *mids, "IDs to watch")->capture_default_str();
  monitor->add_option("--rate", *rate, "refresh rate in Hz")->capture_default_str();
  monitor->add_option("--duration", *duration, "stop after seconds (0 = until Ctrl-C)");
  monitor->add_flag("--fast", *fast, "use Fast Sync Read (firmware >= 45)");
  monitor->callback(
      [=] { throw CLI::RuntimeError(cmd_monitor(*o, *mids, *rate, *duration, *fast)); });
}

}  // namespace avaloha::cli
