// Prints the teleop controller's status while a session runs: when its phase or the
// operator-facing flags change, as a line or (--status) a JSON line. Polls the controller's
// published status on its own thread (the loop never waits for it).
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

#include "app/session.hpp"
#include "host/teleop.hpp"

namespace avaloha::cli {

// --write-demo-trace: a head trace that looks around the table, or (with a task) the operator
// recorded from that task's demonstrator and the run config that plays it. Returns 0.
int write_demo_trace(const std::string& file, const std::string& task, std::uint64_t seed,
                     int episodes, bool at_zero);

class StatusPrinter {
 public:
  StatusPrinter(host::teleop::TeleopController& c, const app::Session& s, int episode,
                bool json_lines);
  ~StatusPrinter();
  StatusPrinter(const StatusPrinter&) = delete;
  StatusPrinter& operator=(const StatusPrinter&) = delete;

 private:
  void run();
  host::teleop::TeleopController& c_;
  const app::Session& s_;
  int episode_;
  bool json_;
  std::mutex m_;
  std::condition_variable cv_;
  bool done_ = false;
  std::thread thread_;
};

}  // namespace avaloha::cli
