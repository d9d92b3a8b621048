// Starts firmware-sim as a child process and talks to it (bus ptys, fault commands).
#pragma once

#include <sys/types.h>

#include <chrono>
#include <map>
#include <string>
#include <vector>

#include "hal/expected.hpp"

namespace avaloha::app {

class FirmwareSimProcess {
 public:
  // `args` are firmware-sim flags (--bus ..., --fault ...); --json is added.
  static Expected<FirmwareSimProcess, std::string> start(const std::string& executable,
                                                         const std::vector<std::string>& args);
  // The executable beside the running program, or $AVALOHA_FIRMWARE_SIM.
  static std::string default_executable();

  FirmwareSimProcess(FirmwareSimProcess&& o) noexcept;
  FirmwareSimProcess& operator=(FirmwareSimProcess&&) = delete;
  FirmwareSimProcess(const FirmwareSimProcess&) = delete;
  ~FirmwareSimProcess();

  // The pty path of a bus, or "" if there is none.
  std::string pty(const std::string& bus) const;
  const std::map<std::string, std::string>& ptys() const { return ptys_; }
  // Sends a command line and returns its answer line ("ok ...", "error ...", or JSON).
  std::string command(const std::string& line,
                      std::chrono::milliseconds timeout = std::chrono::milliseconds(5000));
  // Writes bytes to its stdin as they are (several lines at once, half of one); false when it
  // is not running. Each whole line's answer is then read with next_answer.
  bool send(const std::string& bytes);
  // The next answer line, skipping event lines; "error no answer ..." when none in `timeout`.
  std::string next_answer(std::chrono::milliseconds timeout = std::chrono::milliseconds(5000));
  // Asks it to quit, then kills it if it does not within the bound.
  void stop();
  pid_t pid() const { return pid_; }

 private:
  FirmwareSimProcess() = default;
  std::string read_line(std::chrono::milliseconds timeout);

  pid_t pid_ = -1;
  int in_fd_ = -1;   // its stdin
  int out_fd_ = -1;  // its stdout
  std::string pending_;
  std::map<std::string, std::string> ptys_;
};

}  // namespace avaloha::app
