// `avaloha run`'s pieces that `bench` shares: one session from a config, its summary and exit code.
#pragma once

#include <memory>
#include <string>

#include "app/run_config.hpp"
#include "app/session.hpp"

namespace avaloha::cli {

// Runs a session with Ctrl-C handled; prints the report (or JSON) and returns the exit code.
// A config that needs what this program lacks (act: libtorch; camera devices: OpenCV's videoio)
// is handed to the program that has it (exec, same arguments).
int run_session(const app::RunConfig& config, const std::string& where, bool as_json,
                app::SessionHooks* hooks, bool print_summary);
// The program a config needs (act: avaloha-learn; camera devices: avaloha-media); -1: this one.
int program_for(const app::RunConfig& config);
void print_run_summary(const app::RunReport& report, const host::LoopTiming& timing);
// Says what went wrong (realtime refusals, the episode, an error stop); the exit code.
int finish_run(const app::RunReport& report, const char* command = "run");
// The latency bench's probes (bench_command.cpp): timed arms and cameras, a table after the run.
std::unique_ptr<app::SessionHooks> make_bench_hooks(const std::string& out, bool as_json);

}  // namespace avaloha::cli
