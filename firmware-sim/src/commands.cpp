#include "fwsim/commands.hpp"

#include <sstream>
#include <stdexcept>

#include "protocol/packet.hpp"

namespace avaloha::fwsim {
namespace {

long to_long(const std::string& s, const char* what) {
  try {
    std::size_t used = 0;
    const long v = std::stol(s, &used, 0);
    if (used != s.size()) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw std::invalid_argument(std::string("expected a number for ") + what + ", got '" + s + "'");
  }
}

// "3" -> next 3, "all" -> always, "rate=0.1" -> probability; default: once.
FaultTrigger trigger(const std::vector<std::string>& args, std::size_t at) {
  FaultTrigger t;
  t.remaining = 1;
  if (at >= args.size()) return t;
  const auto& a = args[at];
  if (a == "all") {
    t.remaining = -1;
  } else if (a.rfind("rate=", 0) == 0) {
    t.remaining = 0;
    t.rate = std::stod(a.substr(5));
    if (!(t.rate > 0.0 && t.rate <= 1.0)) throw std::invalid_argument("rate must be in (0, 1]");
  } else {
    t.remaining = static_cast<int>(to_long(a, "count"));
  }
  return t;
}

std::uint8_t id_arg(const Command& c, std::size_t i) {
  if (i >= c.args.size()) throw std::invalid_argument(c.verb + ": missing servo ID");
  const long id = to_long(c.args[i], "servo ID");
  if (id < 0 || id > protocol::kMaxId) throw std::invalid_argument("servo ID must be 0..252");
  return static_cast<std::uint8_t>(id);
}

std::uint8_t hw_bits(const std::string& s) {
  namespace h = protocol::hw_error;
  if (s == "overload") return h::kOverload;
  if (s == "overheat" || s == "overheating") return h::kOverheating;
  if (s == "voltage") return h::kInputVoltage;
  if (s == "encoder") return h::kMotorEncoder;
  if (s == "shock") return h::kElectricalShock;
  return static_cast<std::uint8_t>(to_long(s, "hardware error bits"));
}

}  // namespace

std::string command_help() {
  return "commands (BUS is a bus name, ID a servo ID):\n"
         "  drop BUS [N|all|rate=P]          swallow replies\n"
         "  corrupt BUS [N|all|rate=P]       flip a CRC byte of replies\n"
         "  garbage BUS [N|all|rate=P] [K]   put K random bytes before replies (default 5)\n"
         "  delay BUS MS [N|all|rate=P]      hold replies back by MS milliseconds\n"
         "  silence BUS ID | unsilence BUS ID  a servo that neither executes nor answers\n"
         "  hwerror BUS ID overload|overheat|voltage|encoder|shock|BITS\n"
         "  load BUS ID CURRENT [FROM TO]    extra current (2.69 mA units) in a position range\n"
         "  hand BUS ID TICKS                move a torque-off servo by hand (physical pulses)\n"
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
    if (c.args.size() > 1)
      f.garbage_bytes = static_cast<std::uint32_t>(to_long(c.args[1], "byte count"));
  } else if (c.verb == "delay") {
    if (c.args.empty()) throw std::invalid_argument("delay: missing milliseconds");
    f.delay_ms = static_cast<std::uint32_t>(to_long(c.args[0], "milliseconds"));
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
    l.current_units = static_cast<std::int32_t>(to_long(c.args[1], "current"));
    if (c.args.size() >= 4) {
      l.from_tick = static_cast<std::int32_t>(to_long(c.args[2], "from"));
      l.to_tick = static_cast<std::int32_t>(to_long(c.args[3], "to"));
    }
    s->set_external_load(l);
  } else if (c.verb == "hand") {
    const auto id = id_arg(c, 0);
    Servo* s = chain.find(id);
    if (s == nullptr || c.args.size() < 2) throw std::invalid_argument("hand: BUS ID TICKS");
    if (s->torque_on())
      throw std::invalid_argument("hand: servo " + std::to_string(id) + " holds (torque on)");
    s->move_by_hand(static_cast<std::int32_t>(to_long(c.args[1], "ticks")));
  } else if (c.verb == "unplug") {
    act.unplug = true;
    if (!c.args.empty()) act.replug_after_ms = static_cast<int>(to_long(c.args[0], "replug ms"));
  } else if (c.verb == "replug") {
    act.replug = true;
  } else if (c.verb == "clear") {
    f = Faults{};
  } else {
    throw std::invalid_argument("unknown command '" + c.verb + "'\n" + command_help());
  }
  return act;
}

}  // namespace avaloha::fwsim
