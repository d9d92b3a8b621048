// Real-time settings of the loop's thread (SCHED_FIFO priority, mlockall, CPU affinity) from
// config, with a mode for stock kernels and CI where they cannot be granted.
#pragma once

#include <string>
#include <vector>

namespace avaloha::host {

enum class RealtimeMode {
  kOff,      // do not ask
  kIgnore,   // ask; what is refused is reported and the run goes on (stock kernels, CI)
  kRequire,  // ask; anything refused stops the run before the arms are touched
};

struct RealtimeConfig {
  RealtimeMode mode = RealtimeMode::kOff;
  int fifo_priority = 0;  // 1..99; 0 = keep the normal scheduler
  bool lock_memory = false;
  std::vector<int> cpus;  // empty = any
};

struct RealtimeResult {
  bool ok = true;  // false only in kRequire mode when something was refused
  std::vector<std::string> granted, refused;  // one line each, with the reason
};

// Applies to the calling thread (call it on the loop's thread, before the loop starts).
RealtimeResult apply_realtime(const RealtimeConfig& config);
// "off", "ignore", "require"; false for anything else.
bool parse_realtime_mode(const std::string& text, RealtimeMode& out);

}  // namespace avaloha::host
