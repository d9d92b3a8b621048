// `avaloha dxl`: the bus tool for bring-up (scan, ping, registers by name, ID/baud changes,
// reboot, live monitor).
#include <unistd.h>

#include <csignal>
#include <iomanip>
#include <iostream>
#include <memory>
#include <thread>

#include "dxl_command.hpp"
#include "protocol/arm_layout.hpp"
#include "protocol/units.hpp"

namespace avaloha::cli {
namespace {

using namespace avaloha::cli::dxl;

namespace p = avaloha::protocol;
namespace t = avaloha::hal::maintenance;
using json = nlohmann::json;

volatile std::sig_atomic_t g_interrupted = 0;
void on_sigint(int) {
  g_interrupted = 1;
}

json servo_json(const t::FoundServo& f) {
  return {{"id", f.id},
          {"baud", f.baud},
          {"model", f.model},
          {"model_name", t::model_name(f.model)},
          {"firmware", f.firmware},
          {"joint", f.joint},
          {"drive_mode", f.drive_mode},
          {"operating_mode", f.operating_mode},
          {"secondary_id", f.secondary_id},
          {"return_delay", f.return_delay},
          {"torque", f.torque},
          {"hardware_error", f.hardware_error}};
}

void print_scan(const std::string& port, const t::ScanReport& r) {
  std::cout
      << "ID  baud     model        fw  joint             drive op  2nd-ID rdt  torque hw-err\n";
  for (const auto& f : r.servos) {
    std::cout << std::left << std::setw(4) << int{f.id} << std::setw(9) << f.baud << std::setw(13)
              << t::model_name(f.model) << std::setw(4) << int{f.firmware} << std::setw(18)
              << f.joint << std::setw(6) << f.drive_mode << std::setw(4) << f.operating_mode
              << std::setw(7) << f.secondary_id << std::setw(5) << f.return_delay << std::setw(7)
              << f.torque << f.hardware_error << "\n";
  }
  std::cout << r.servos.size() << " servo(s) on " << port << "\n";
  for (const auto& l : r.layouts)
    std::cout << "matches " << l.layout << " at " << l.baud << " bps: " << l.description << "\n";
  if (r.servos.empty())
    std::cout << "no servo answered: check power (12 V), the cable, and try --bauds all\n";
  for (const auto& w : r.warnings)
    std::cout << "warning: " << warning_text(w) << "\n";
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
  if (!o.json) std::cerr << "scanning " << ids.size() << " IDs at " << bauds_spec << " bps...\n";
  t::ScanOptions so;
  so.label = label;
  const auto r = t::scan(*bus, ids, bauds, so);
  if (!r) return fail(r.error(), o);
  if (o.json) {
    json j = {{"port", o.port}, {"servos", json::array()}, {"layouts", json::array()}};
    for (const auto& f : r->servos)
      j["servos"].push_back(servo_json(f));
    for (const auto& l : r->layouts)
      j["layouts"].push_back(
          {{"layout", l.layout}, {"description", l.description}, {"baud", l.baud}});
    j["warnings"] = json::array();
    for (const auto& w : r->warnings)
      j["warnings"].push_back(warning_text(w));
    print_json(j);
  } else {
    print_scan(o.port, *r);
  }
  return r->servos.empty() ? 1 : 0;
}

void print_samples(const BusOptions& o, std::size_t cycle, double t, double round_trip_ms,
                   std::span<const t::ServoSample> samples, bool tty) {
  if (o.json) {
    json line = {{"t", t}, {"servos", json::array()}};
    for (const auto& s : samples) {
      json js = {{"id", s.id}, {"link", hal::link_status_name(s.link)}};
      if (s.link == hal::LinkStatus::kOk) {
        js["position"] = s.position;
        js["current"] = s.current;
        js["velocity"] = s.velocity;
        js["temperature"] = s.temperature;
        js["error"] = s.error;
      }
      if (s.hardware_error >= 0) js["hardware_error"] = s.hardware_error;
      line["servos"].push_back(js);
    }
    std::cout << line.dump() << std::endl;
    return;
  }
  if (tty) std::cout << "\x1b[H\x1b[2J";
  std::cout << o.port << "  cycle " << cycle << "  round trip " << round_trip_ms << " ms\n"
            << "ID  position  rad      current_mA  vel_rad/s  temp  hw-err  link\n";
  for (const auto& s : samples) {
    std::cout << std::left << std::setw(4) << int{s.id};
    if (s.link == hal::LinkStatus::kOk) {
      std::cout << std::setw(10) << s.position << std::setw(9) << std::setprecision(3) << std::fixed
                << p::position_to_rad(s.position) << std::setw(12) << p::current_to_ma(s.current)
                << std::setw(11) << p::velocity_to_rad_s(s.velocity) << std::setw(6)
                << s.temperature << std::setw(8) << s.hardware_error << "ok\n";
    } else {
      std::cout << std::setw(56) << "" << hal::link_status_name(s.link) << "\n";
    }
    std::cout.unsetf(std::ios::fixed);
  }
  std::cout.flush();
}

int cmd_monitor(BusOptions& o, const std::string& ids_spec, double rate, double duration,
                bool fast) {
  const auto ids = parse_ids(ids_spec);
  if (!(rate > 0 && rate <= 1000)) {
    std::cerr << "avaloha: --rate must be in (0, 1000] Hz\n";
    return 2;
  }
  auto bus = open_bus(o);
  if (!bus) return 2;
  t::Monitor monitor(ids, fast);
  std::signal(SIGINT, on_sigint);
  const bool tty = isatty(STDOUT_FILENO) && !o.json;
  const auto period = std::chrono::duration<double>(1.0 / rate);
  const auto start = std::chrono::steady_clock::now();
  auto next = start;
  for (std::size_t cycle = 1; !g_interrupted; ++cycle) {
    const auto samples = monitor.sample(*bus);
    const double t =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    print_samples(o, cycle, t,
                  std::chrono::duration<double, std::milli>(monitor.last_round_trip()).count(),
                  samples, tty);
    if (duration > 0 && t >= duration) break;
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
  auto override_safety = std::make_shared<bool>(false);
  write->add_option("register", *reg, "register name (any spelling) or address")->required();
  write->add_option("value", *value, "raw value (or SI with --si)")->required();
  write->add_flag("--si", *si, "value is in SI units (rad, rad/s, mA, ...)");
  write->add_flag("--override-safety-register", *override_safety,
                  "write a safety register (drive / operating mode, secondary ID, protocol, "
                  "homing offset, limits) that the calibration and the safety envelope rely on; "
                  "nothing then re-checks them (ID and baud: set-id / set-baud)");
  write->callback([=] {
    throw CLI::RuntimeError(
        cmd_write(*o, static_cast<std::uint8_t>(*id), *reg, *value, *si, *override_safety));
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
