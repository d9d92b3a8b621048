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
inline Run run_avaloha(const std::string& args) {
  return run_command(std::string(AVALOHA_CLI_EXE) + " " + args);
}
#endif

}  // namespace avaloha::testing
