#include "fwsim/commands.hpp"

#include <cctype>
#include <sstream>
#include <stdexcept>

#include "protocol/control_table.hpp"
#include "protocol/packet.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::fwsim {
namespace {

// A whole number in lo..hi, decimal or 0x..: anything else (a sign past the range, 1e3, 12abc,
// a value that wraps) is refused naming what it was for.
long to_long(const std::string& s, const char* what, long lo, long hi) {
  long v = 0;
  try {
    std::size_t used = 0;
    v = std::stol(s, &used, 0);
    if (used != s.size()) throw std::invalid_argument(s);
  } catch (const std::exception&) {
    throw std::invalid_argument(std::string("expected a whole number for ") + what + ", got '" + s +
                                "'");
  }
  if (v < lo || v > hi)
    throw std::invalid_argument(std::string(what) + " must be " + std::to_string(lo) + ".." +
                                std::to_string(hi) + ", got " + s);
  return v;
}

// The X-series' extended position range: +-256 turns.
constexpr long kMaxTicks = 1'048'575;

// "3" -> next 3, "all" -> always, "rate=0.1" -> probability; default: once.
FaultTrigger trigger(const std::vector<std::string>& args, std::size_t at) {
  FaultTrigger t;
  t.remaining = 1;
  for (std::size_t i = at; i < args.size(); ++i)
    if (args[i].rfind("after=", 0) == 0)
      t.skip = static_cast<int>(
          to_long(args[i].substr(6), "after (replies let through first)", 0, 1'000'000));
  if (at >= args.size() || args[at].rfind("after=", 0) == 0) return t;
  const auto& a = args[at];
  if (a == "all") {
    t.remaining = -1;
  } else if (a.rfind("rate=", 0) == 0) {
    t.remaining = 0;
    const std::string p = a.substr(5);
    std::size_t used = 0;
    try {
      t.rate = std::stod(p, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != p.size() || !(t.rate > 0.0 && t.rate <= 1.0))
      throw std::invalid_argument("rate must be a number in (0, 1], got '" + p + "'");
  } else {
    t.remaining = static_cast<int>(to_long(a, "count (N, all or rate=P)", 1, 1'000'000));
  }
  return t;
}

std::uint8_t id_arg(const Command& c, std::size_t i) {
  if (i >= c.args.size()) throw std::invalid_argument(c.verb + ": missing servo ID");
  return static_cast<std::uint8_t>(to_long(c.args[i], "servo ID", 0, protocol::kMaxId));
}

std::uint8_t hw_bits(const std::string& s) {
  namespace h = protocol::hw_error;
  if (s == "overload") return h::kOverload;
  if (s == "overheat" || s == "overheating") return h::kOverheating;
  if (s == "voltage") return h::kInputVoltage;
  if (s == "encoder") return h::kMotorEncoder;
  if (s == "shock") return h::kElectricalShock;
  return static_cast<std::uint8_t>(to_long(s, "hardware error bits", 0, 255));
}

}  // namespace

std::string command_help() {
  return "commands (BUS is a bus name, ID a servo ID):\n"
         "  drop BUS [N|all|rate=P]          swallow replies\n"
         "       ... after=K                 (any fault: let K replies through first)\n"
         "  corrupt BUS [N|all|rate=P]       flip a CRC byte of replies\n"
         "  garbage BUS [N|all|rate=P] [K]   put K random bytes before replies (default 5)\n"
         "  delay BUS MS [N|all|rate=P]      hold replies back by MS milliseconds\n"
         "  silence BUS ID | unsilence BUS ID  a servo that neither executes nor answers\n"
         "  hwerror BUS ID overload|overheat|voltage|encoder|shock|BITS\n"
         "  load BUS ID CURRENT [FROM TO]    extra current (2.69 mA units) in a position range\n"
         "  hand BUS ID TICKS                move a torque-off servo by hand (physical pulses)\n"
         "  play FILE [wait]                 hand moves from FILE ('t_ms BUS ID TICKS' lines), "
         "each\n"
         "                                   at its time from now; wait: answer after the last\n"
         "  unplug BUS [REPLUG_MS] | replug BUS   the adapter vanishes (and comes back)\n"
         "  clear BUS                        remove all faults\n"
         "  status                           print a JSON line with every bus and servo\n"
         "  quit\n";
}

Command parse_command(const std::string& line) {
  std::istringstream in(line);
  Command c;
  in >> c.verb;
  if (c.verb.empty()) throw std::invalid_argument("empty command");
  if (c.verb == "status" || c.verb == "quit" || c.verb == "help") return c;
  if (c.verb == "play") {  // the file rides in `bus`
    if (!(in >> c.bus))
      throw std::invalid_argument("play: give a file of 't_ms BUS ID TICKS' lines");
    for (std::string a; in >> a;) {
      if (a != "wait") throw std::invalid_argument("play FILE [wait]: unknown '" + a + "'");
      c.args.push_back(a);
    }
    return c;
  }
  if (!(in >> c.bus)) throw std::invalid_argument(c.verb + ": missing bus name");
  for (std::string a; in >> a;)
    c.args.push_back(a);
  return c;
}

PortAction apply_command(const Command& c, Chain& chain) {
  auto& f = chain.faults();
  PortAction act;
  if (c.verb == "drop") {
    f.drop = trigger(c.args, 0);
  } else if (c.verb == "corrupt") {
    f.corrupt = trigger(c.args, 0);
  } else if (c.verb == "garbage") {
    f.garbage = trigger(c.args, 0);
    if (c.args.size() > 1 && c.args[1].rfind("after=", 0) != 0)
      f.garbage_bytes =
          static_cast<std::uint32_t>(to_long(c.args[1], "garbage byte count", 1, 255));
  } else if (c.verb == "delay") {
    if (c.args.empty()) throw std::invalid_argument("delay: missing milliseconds");
    // Up to 10 s: past that the host's every timeout has long gone; use silence instead.
    f.delay_ms = static_cast<std::uint32_t>(to_long(c.args[0], "delay milliseconds", 0, 10'000));
    f.delay = trigger(c.args, 1);
  } else if (c.verb == "silence") {
    f.silent.insert(id_arg(c, 0));
  } else if (c.verb == "unsilence") {
    f.silent.erase(id_arg(c, 0));
  } else if (c.verb == "hwerror") {
    const auto id = id_arg(c, 0);
    if (c.args.size() < 2) throw std::invalid_argument("hwerror: missing error kind");
    Servo* s = chain.find(id);
    if (s == nullptr) throw std::invalid_argument("hwerror: no servo " + std::to_string(id));
    s->raise_hardware_error(hw_bits(c.args[1]));
  } else if (c.verb == "load") {
    const auto id = id_arg(c, 0);
    Servo* s = chain.find(id);
    if (s == nullptr || c.args.size() < 2)
      throw std::invalid_argument("load: BUS ID CURRENT [FROM TO]");
    ExternalLoad l;
    l.current_units = static_cast<std::int32_t>(to_long(c.args[1], "current", -2047, 2047));
    if (c.args.size() >= 4) {
      l.from_tick = static_cast<std::int32_t>(to_long(c.args[2], "from", -kMaxTicks, kMaxTicks));
      l.to_tick = static_cast<std::int32_t>(to_long(c.args[3], "to", -kMaxTicks, kMaxTicks));
    }
    s->set_external_load(l);
  } else if (c.verb == "hand") {
    const auto id = id_arg(c, 0);
    Servo* s = chain.find(id);
    if (s == nullptr || c.args.size() < 2) throw std::invalid_argument("hand: BUS ID TICKS");
    if (s->torque_on())
      throw std::invalid_argument("hand: servo " + std::to_string(id) + " holds (torque on)");
    s->move_by_hand(
        static_cast<std::int32_t>(to_long(c.args[1], "hand ticks", -kMaxTicks, kMaxTicks)));
  } else if (c.verb == "unplug") {
    act.unplug = true;
    if (!c.args.empty())
      act.replug_after_ms = static_cast<int>(to_long(c.args[0], "replug milliseconds", 0, 600'000));
  } else if (c.verb == "replug") {
    act.replug = true;
  } else if (c.verb == "clear") {
    f = Faults{};
  } else {
    throw std::invalid_argument("unknown command '" + c.verb + "'\n" + command_help());
  }
  return act;
}

BusSpec parse_bus_spec(const std::string& spec) {
  const auto eq = spec.find('=');
  if (eq == std::string::npos || eq == 0)
    throw std::invalid_argument("--bus '" + spec + "': expected NAME=LAYOUT, e.g. " +
                                avaloha::protocol::bus_spec_example());
  BusSpec b;
  b.name = spec.substr(0, eq);
  for (const char ch : b.name)
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '-'))
      throw std::invalid_argument("--bus '" + spec +
                                  "': a bus name is letters, digits, _ and - (it names a link)");
  std::stringstream rest(spec.substr(eq + 1));
  std::string layout_name;
  std::getline(rest, layout_name, ',');
  b.layout = protocol::find_layout(layout_name);
  if (b.layout == nullptr) {
    std::string known;
    for (const auto& l : protocol::all_layouts())
      known += " " + std::string(l.name);
    throw std::invalid_argument("--bus '" + spec + "': unknown layout '" + layout_name +
                                "'; known:" + known);
  }
  for (std::string opt; std::getline(rest, opt, ',');) {
    const auto e = opt.find('=');
    const std::string key = opt.substr(0, e);
    const std::string val = e == std::string::npos ? "" : opt.substr(e + 1);
    const std::string where = "--bus '" + spec + "': " + key;
    try {
      if (key == "factory") {
        b.options.factory_ids.insert(
            static_cast<std::uint8_t>(to_long(val, "factory (a servo ID)", 0, protocol::kMaxId)));
      } else if (key == "baud") {
        const long bps = to_long(val, "baud (bits per second)", 1, 10'500'000);
        const auto r = protocol::register_from_baud(static_cast<std::uint32_t>(bps));
        if (!r)
          throw std::invalid_argument(val +
                                      " is not a Dynamixel rate (9600, 57600, 115200, 1000000, "
                                      "2000000, 3000000, 4000000, 4500000, 10500000)");
        b.options.baud_register = *r;
      } else if (key == "rdt") {
        // Return Delay Time, in 2 us units; the register holds 0..254.
        b.options.return_delay = static_cast<int>(to_long(val, "rdt (2 us units)", 0, 254));
      } else {
        throw std::invalid_argument("unknown option (factory=ID, baud=BPS, rdt=N)");
      }
    } catch (const std::invalid_argument& x) {
      throw std::invalid_argument(where + ": " + x.what());
    }
  }
  return b;
}

}  // namespace avaloha::fwsim
