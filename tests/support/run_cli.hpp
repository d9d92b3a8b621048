// Test helper: runs the avaloha command as a user would and captures exit code and output.
#pragma once

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <string>

namespace avaloha::testing {

struct Run {
  int code = -1;
  std::string out;  // stdout and stderr together
};

// Any command line, through the shell, stdout and stderr together.
inline Run run_command(const std::string& line) {
  Run r;
  FILE* f = popen((line + " 2>&1").c_str(), "r");
  if (!f) return r;
  std::array<char, 4096> buf{};
  while (fgets(buf.data(), buf.size(), f))
    r.out += buf.data();
  const int status = pclose(f);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

#ifdef AVALOHA_CLI_EXE
// Bus commands (dxl, bringup) get a reply margin fit for firmware-sim on two busy cores, unless
// the test sets one: the tool's 5 ms default is for servos that answer in hardware, and a chain
// that is a process can wait longer than 50 ms for a core (seen: 5 of 200 `dxl write`s lost at
// 50 ms beside four CPU-bound processes, none at 500). Only a probe of an absent ID pays it.
inline Run run_avaloha(const std::string& args) {
  const bool bus = (args.rfind("dxl ", 0) == 0 || args.rfind("bringup ", 0) == 0) &&
                   args.find("--port") != std::string::npos;
  const bool margin = bus && args.find("--margin-ms") == std::string::npos;
  return run_command(std::string(AVALOHA_CLI_EXE) + " " + args +
                     (margin ? " --margin-ms 200" : ""));
}
#endif

}  // namespace avaloha::testing
