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

#include "protocol/robot_description.hpp"

namespace avaloha::cli {

void add_bus_options(CLI::App& cmd, BusOptions& o, bool port_required) {
  auto* p = cmd.add_option(
      "--port", o.port,
      "serial device of the arm, e.g. /dev/ttyDXL_" + std::string(protocol::arms()[0].bus));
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
  hal::BusConfig cfg;
  try {
    cfg = hal::bus_config(o.port, o.baud, o.margin_ms, o.latency_ms, o.return_delay_us);
  } catch (const std::invalid_argument& e) {
    std::cerr << "avaloha: " << e.what() << "\n";
    return std::nullopt;
  }
  auto bus = hal::DxlBus::open(cfg);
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

std::string user_message(const std::exception& e) {
  std::string m = e.what();
  for (const char* cut : {"\nException raised from", "Exception raised from", "\nframe #"}) {
    const auto at = m.find(cut);
    if (at != std::string::npos) m.erase(at);
  }
  while (!m.empty() && (m.back() == '\n' || m.back() == ' '))
    m.pop_back();
  return m;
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
