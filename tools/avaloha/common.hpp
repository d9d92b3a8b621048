// Shared pieces of the avaloha subcommands: bus options, ID ranges, output and statistics.
#pragma once

#include <CLI/CLI.hpp>
#include <atomic>
#include <cstdint>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "hal/dxl_bus.hpp"
#include "protocol/control_table.hpp"

namespace avaloha::cli {

struct BusOptions {
  std::string port;
  std::uint32_t baud = 1000000;
  double margin_ms = 5.0;
  double latency_ms = 1.0;
  double return_delay_us = 0.0;
  bool json = false;
};

// Adds --port, --baud, --margin-ms, --latency-ms, --json to a subcommand.
void add_bus_options(CLI::App& cmd, BusOptions& o, bool port_required = true);

// Opens the bus or prints what is wrong and what to do; nullopt on failure.
std::optional<hal::DxlBus> open_bus(const BusOptions& o);

// A bad flag value: says which flag and what to do; the subcommand prints it and exits 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// While it lives, Ctrl-C and SIGTERM set flag() instead of ending the process, so a loop can
// finish its tick and the run save what it recorded; the previous handlers come back after.
class StopOnSignal {
 public:
  StopOnSignal();
  ~StopOnSignal();
  StopOnSignal(const StopOnSignal&) = delete;
  StopOnSignal& operator=(const StopOnSignal&) = delete;
  const std::atomic<bool>& flag() const noexcept;
  bool requested() const noexcept { return flag().load(); }

 private:
  void (*previous_int_)(int);
  void (*previous_term_)(int);
};

// What an exception says to a user: its message without the C++ backtrace libtorch appends
// ("Exception raised from ... frame #0 ...").
std::string user_message(const std::exception& e);

// Runs a subcommand's body and ends it: bad input of any kind (a UsageError, or a library's
// std::runtime_error / std::invalid_argument, each naming what is wrong) prints "avaloha NAME:
// what" and exits 2; otherwise the body's own exit code.
template <class Body>
[[noreturn]] void run_subcommand(const char* name, Body&& body) {
  int rc = 0;
  try {
    rc = body();
  } catch (const std::exception& e) {
    std::cerr << "avaloha " << name << ": " << user_message(e) << "\n";
    rc = 2;
  }
  throw CLI::RuntimeError(rc);
}

// "0.1,-2,3e-3" -> numbers; throws UsageError naming `flag` for anything not a finite number.
std::vector<double> parse_numbers(const std::string& flag, const std::string& text);
// "1-9", "1,2,4", "0-20,100" -> ids; throws CLI::ValidationError on bad input.
std::vector<std::uint8_t> parse_ids(const std::string& spec);
std::vector<std::uint32_t> parse_bauds(const std::string& spec);

// Says why a servo did not answer, with the usual causes.
using hal::describe_failure;

// p50 / p99 / max of a sample set, in the samples' unit.
struct Percentiles {
  double p50 = 0, p99 = 0, max = 0, mean = 0;
  std::size_t n = 0;
};
Percentiles percentiles(std::vector<double> v);

void print_json(const nlohmann::json& j);

// The three programs behind the one command, in the order each contains the one before.
enum class Program { kCore, kMedia, kLearn };
// The program a command line needs, from its subcommand (`run` decides later, from its config).
Program program_for(int argc, char** argv);
// Lists the subcommands that `here` hands over (name and summary), for --help.
void list_forwarded(CLI::App& app, CLI::App& sim, Program here);
// The one-line summary of a subcommand that another program may list for it ("" if none).
const char* summary(std::string_view subcommand);
// The command line as main() got it, for handing a call over unchanged.
void set_program_args(int argc, char** argv);
// Replaces this process by `program` (beside this one) with the same arguments; returns 2 with a
// message only when it cannot.
int exec_program(Program program);

// Register subcommands on the top-level app.
void register_dxl(CLI::App& app);
void register_demo(CLI::App& app);
CLI::App* register_sim(CLI::App& app);  // `sim` and `sim info`
void register_sim_render(CLI::App* sim_command);
void register_kin(CLI::App& app);
void register_gaze(CLI::App* sim_command);
void register_collect(CLI::App& app);
void register_recover(CLI::App& app);
void register_dataset(CLI::App& app);  // export to LeRobot v3.0, info
void register_replay(CLI::App& app);
void register_bench(CLI::App& app);
void register_train(CLI::App& app);    // needs avaloha::act (libtorch)
void register_eval(CLI::App& app);     // needs avaloha::act and sim/
void register_act(CLI::App& app);      // needs avaloha::act (libtorch)
void register_sweep(CLI::App& app);    // needs avaloha::app_sweep (OpenCV plots)
void register_bringup(CLI::App& app);  // needs OpenCV (plots, camera check)
void register_run(CLI::App& app);      // needs sim/ and host/
void register_teleop(CLI::App& app);   // needs sim/ and host/

}  // namespace avaloha::cli
