#include "common.hpp"

#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstring>
#include <filesystem>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <numeric>
#include <sstream>

namespace avaloha::cli {

void add_bus_options(CLI::App& cmd, BusOptions& o, bool port_required) {
  auto* p =
      cmd.add_option("--port", o.port, "serial device of the arm, e.g. /dev/ttyDXL_puppet_left");
  if (port_required) p->required();
  cmd.add_option("--baud", o.baud, "bus speed in bps")->capture_default_str();
  cmd.add_option("--margin-ms", o.margin_ms, "slack added to every reply timeout")
      ->capture_default_str();
  cmd.add_option("--latency-ms", o.latency_ms,
                 "USB adapter latency timer (FTDI: 1 ms with the udev rule, 16 ms without)")
      ->capture_default_str();
  cmd.add_flag("--json", o.json, "machine-readable output");
}

std::optional<hal::DxlBus> open_bus(const BusOptions& o) {
  auto bus = hal::DxlBus::open(
      hal::bus_config(o.port, o.baud, o.margin_ms, o.latency_ms, o.return_delay_us));
  if (!bus) {
    std::cerr << "avaloha: " << bus.error().message << "\n";
    return std::nullopt;
  }
  if (const auto w = hal::latency_timer_warning(*bus); !w.empty()) std::cerr << w << "\n";
  return std::move(bus.value());
}

namespace {
long parse_number(const std::string& s, const std::string& what) {
  try {
    std::size_t used = 0;
    const long v = std::stol(s, &used, 0);
    if (used != s.size()) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw CLI::ValidationError(what, "'" + s + "' is not a number");
  }
}
}  // namespace

std::vector<double> parse_numbers(const std::string& flag, const std::string& text) {
  std::vector<double> v;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, ',');) {
    std::size_t used = 0;
    double x = 0;
    try {
      x = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != item.size() || !std::isfinite(x))
      throw UsageError(flag + ": '" + item + "' is not a finite number");
    v.push_back(x);
  }
  return v;
}

std::vector<std::vector<double>> read_number_rows(const std::string& path, std::size_t width) {
  std::ifstream f(path);
  if (!f) throw UsageError("cannot read " + path);
  std::vector<std::vector<double>> rows;
  std::string line;
  for (int n = 1; std::getline(f, line); ++n) {
    if (line.empty() || line[0] == '#') continue;
    auto row = parse_numbers(path + ":" + std::to_string(n), line);
    if (width > 0 && row.size() != width)
      throw UsageError(path + ":" + std::to_string(n) + ": " + std::to_string(row.size()) +
                       " values, expected " + std::to_string(width));
    rows.push_back(std::move(row));
  }
  return rows;
}

std::vector<std::uint8_t> parse_ids(const std::string& spec) {
  std::vector<std::uint8_t> ids;
  std::stringstream in(spec);
  for (std::string part; std::getline(in, part, ',');) {
    const auto dash = part.find('-');
    long lo = 0, hi = 0;
    if (dash == std::string::npos) {
      lo = hi = parse_number(part, "--ids");
    } else {
      lo = parse_number(part.substr(0, dash), "--ids");
      hi = parse_number(part.substr(dash + 1), "--ids");
    }
    if (lo < 0 || hi > protocol::kMaxId || lo > hi) {
      throw CLI::ValidationError("--ids", "'" + part + "': IDs run from 0 to 252");
    }
    for (long i = lo; i <= hi; ++i)
      ids.push_back(static_cast<std::uint8_t>(i));
  }
  if (ids.empty()) throw CLI::ValidationError("--ids", "no IDs given");
  return ids;
}

std::vector<std::uint32_t> parse_bauds(const std::string& spec) {
  std::vector<std::uint32_t> out;
  if (spec == "all") {
    for (std::uint8_t v = 0; v < 8; ++v)
      out.push_back(*protocol::baud_from_register(v));
    return out;
  }
  std::stringstream in(spec);
  for (std::string part; std::getline(in, part, ',');) {
    const long b = parse_number(part, "--bauds");
    if (!protocol::register_from_baud(static_cast<std::uint32_t>(b))) {
      throw CLI::ValidationError("--bauds",
                                 part +
                                     " is not a Dynamixel baud rate (9600, 57600, "
                                     "115200, 1000000, 2000000, 3000000, 4000000, 4500000)");
    }
    out.push_back(static_cast<std::uint32_t>(b));
  }
  return out;
}

const protocol::ModelInfo* probe_model(hal::DxlBus& bus, std::uint8_t id, bool quiet) {
  const auto ping = bus.ping(id);
  if (ping.link != hal::LinkStatus::kOk) {
    if (!quiet) {
      hal::ServoReply r;
      r.id = id;
      r.link = ping.link;
      std::cerr << "avaloha: " << describe_failure(r, bus.baud()) << "\n";
    }
    return nullptr;
  }
  const auto* m = protocol::find_model(ping.model);
  if (m == nullptr && !quiet) {
    std::cerr << "avaloha: ID " << int{id} << " is model " << ping.model
              << ", which has no control table here (known: XM540-W270, XM430-W350, XL430-W250)\n";
  }
  return m;
}

std::int64_t decode(const protocol::RegisterInfo& reg, std::span<const std::uint8_t> bytes) {
  return reg.is_signed ? std::int64_t{protocol::get_le_signed(bytes)}
                       : std::int64_t{protocol::get_le(bytes)};
}

std::string format_si(const protocol::RegisterInfo& reg, std::int64_t raw) {
  if (reg.unit == protocol::Unit::kNone) return "";
  std::ostringstream s;
  s.precision(4);
  s << std::fixed << protocol::to_si(reg.unit, raw) << " " << protocol::si_symbol(reg.unit);
  return s.str();
}

Percentiles percentiles(std::vector<double> v) {
  Percentiles p;
  p.n = v.size();
  if (v.empty()) return p;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) {
    return v[std::min(v.size() - 1, static_cast<std::size_t>(q * (v.size() - 1) + 0.5))];
  };
  p.p50 = at(0.5);
  p.p99 = at(0.99);
  p.max = v.back();
  p.mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  return p;
}

void print_json(const nlohmann::json& j) {
  std::cout << j.dump(2) << std::endl;
}

namespace {
std::atomic<bool> g_stop_requested{false};
void request_stop(int) {
  g_stop_requested.store(true);
}
}  // namespace

StopOnSignal::StopOnSignal() {
  g_stop_requested = false;
  previous_int_ = std::signal(SIGINT, request_stop);
  previous_term_ = std::signal(SIGTERM, request_stop);
}

StopOnSignal::~StopOnSignal() {
  std::signal(SIGINT, previous_int_);
  std::signal(SIGTERM, previous_term_);
}

const std::atomic<bool>& StopOnSignal::flag() const noexcept {
  return g_stop_requested;
}

}  // namespace avaloha::cli

namespace avaloha::cli {
namespace {
int g_argc = 0;
char** g_argv = nullptr;

struct Forwarded {
  const char* parent;  // "" top level, "sim"
  const char* name;
  Program program;
};
constexpr Forwarded kForwarded[] = {
    {"", "demo", Program::kMedia},      {"", "replay", Program::kMedia},
    {"", "bench", Program::kMedia},     {"", "bringup", Program::kMedia},
    {"sim", "render", Program::kMedia}, {"sim", "gaze", Program::kMedia},
    {"", "train", Program::kLearn},     {"", "eval", Program::kLearn},
};

const char* program_name(Program p) {
  switch (p) {
    case Program::kCore:
      return "avaloha";
    case Program::kMedia:
      return "avaloha-media";
    case Program::kLearn:
      return "avaloha-learn";
  }
  return "avaloha";
}
}  // namespace

const char* summary(std::string_view subcommand) {
  struct Entry {
    std::string_view name;
    const char* text;
  };
  static constexpr Entry kSummaries[] = {
      {"demo",
       "the main job: a scripted peg insertion with active vision on the simulation, recorded "
       "with six cameras (--bus: firmware-sim's five buses driven at 50 Hz instead)"},
      {"replay",
       "inspect an episode, replay its actions in the simulation (--check) and export its "
       "cameras (--video, --sheet)"},
      {"bench",
       "latency of every stage of the tick on a run config's backend (sim, hil, dxl): bus round "
       "trip per arm vs its wire time, IK, controller/policy, camera frame age, render, physics, "
       "record, tick work, interval and jitter vs the period; table, JSON and a histogram plot"},
      {"bringup",
       "guided bring-up of an arm (the 7-DoF AV arm by default): discover (servos across baud "
       "rates, replacements moved into place), configure (modes, limits, the pan servo, "
       "shadows), zero and directions (torque off, by hand), sweep (slow wrist sweeps watching "
       "current, limits narrowed at a spike), camera (ZED Mini side-by-side check), write "
       "(calibration file + report). Each step shows its changes and asks before writing; exit 1 "
       "on a fault, 3 when a change was not approved"},
      {"render", "render every camera of a task at a seed"},
      {"gaze",
       "the AV arm watches points in turn (look-at + DLS, closed loop); images, video, gaze "
       "error"},
      {"train",
       "train ACT on a dataset of episodes (avaloha collect) for a camera configuration; "
       "checkpoints in LeRobot's layout under OUT/checkpoints/<step>/pretrained_model"},
      {"eval",
       "roll ACT checkpoints out in the simulation on seeded starts, in parallel; the stage "
       "table (per stage, % of episodes) as markdown, CSV and a plot, and rollout videos"},
  };
  for (const auto& e : kSummaries)
    if (e.name == subcommand) return e.text;
  return "";
}

Program program_for(int argc, char** argv) {
  // The first two words that are not options: the subcommand and, for `sim`, its subcommand.
  std::string_view words[2];
  int n = 0;
  for (int i = 1; i < argc && n < 2; ++i) {
    if (argv[i][0] == '-') {
      if (n == 0) return Program::kCore;  // a top-level flag (--help, --version)
      break;
    }
    words[n++] = argv[i];
  }
  for (const auto& f : kForwarded) {
    if (f.parent[0] == '\0' && words[0] == f.name) return f.program;
    if (f.parent[0] != '\0' && words[0] == f.parent && words[1] == f.name) return f.program;
  }
  return Program::kCore;
}

void list_forwarded(CLI::App& app, CLI::App& sim, Program here) {
  for (const auto& f : kForwarded) {
    if (f.program <= here) continue;
    CLI::App& parent = f.parent[0] == '\0' ? app : sim;
    // Never reached: main() hands these over before parsing. allow_extras keeps CLI11 quiet.
    parent.add_subcommand(f.name, summary(f.name))->allow_extras();
  }
}

void set_program_args(int argc, char** argv) {
  g_argc = argc;
  g_argv = argv;
}

int exec_program(Program program) {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  const auto path = (ec ? std::filesystem::path(".") : self.parent_path()) / program_name(program);
  if (g_argv != nullptr && g_argc > 0) {
    std::vector<char*> args(g_argv, g_argv + g_argc);
    args.push_back(nullptr);
    ::execv(path.c_str(), args.data());
  }
  std::cerr << "avaloha: " << (g_argc > 1 ? g_argv[1] : "this") << " needs " << path.string()
            << (program == Program::kLearn ? " (a build with libtorch, AVALOHA_ACT=ON)" : "")
            << ": " << std::strerror(errno) << "; build it with `ninja -C build "
            << program_name(program) << "`\n";
  return 2;
}

}  // namespace avaloha::cli
