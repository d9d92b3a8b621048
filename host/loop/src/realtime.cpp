// Real-time settings: sched_setscheduler, mlockall, pthread_setaffinity_np, each reported.
#include "host/realtime.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstring>

namespace avaloha::host {

bool parse_realtime_mode(const std::string& text, RealtimeMode& out) {
  if (text == "off")
    out = RealtimeMode::kOff;
  else if (text == "ignore")
    out = RealtimeMode::kIgnore;
  else if (text == "require")
    out = RealtimeMode::kRequire;
  else
    return false;
  return true;
}

RealtimeResult apply_realtime(const RealtimeConfig& c) {
  RealtimeResult r;
  if (c.mode == RealtimeMode::kOff) return r;
  auto refuse = [&](const std::string& what, int err) {
    r.refused.push_back(what + ": " + std::strerror(err) +
                        (err == EPERM ? " (needs CAP_SYS_NICE / an rtprio limit in "
                                        "/etc/security/limits.d, or run with realtime.mode "
                                        "\"ignore\")"
                                      : ""));
  };
  if (c.fifo_priority > 0) {
    sched_param sp{};
    sp.sched_priority = c.fifo_priority;
    const int e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
    if (e == 0)
      r.granted.push_back("SCHED_FIFO priority " + std::to_string(c.fifo_priority));
    else
      refuse("SCHED_FIFO priority " + std::to_string(c.fifo_priority), e);
  }
  if (c.lock_memory) {
    if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0)
      r.granted.push_back("mlockall");
    else
      refuse("mlockall", errno);
  }
  if (!c.cpus.empty()) {
    cpu_set_t set;
    CPU_ZERO(&set);
    std::string list;
    for (int cpu : c.cpus) {
      if (cpu >= 0 && cpu < CPU_SETSIZE) CPU_SET(cpu, &set);
      list += (list.empty() ? "" : ",") + std::to_string(cpu);
    }
    const int e = pthread_setaffinity_np(pthread_self(), sizeof set, &set);
    if (e == 0)
      r.granted.push_back("CPU affinity " + list);
    else
      refuse("CPU affinity " + list, e);
  }
  r.ok = c.mode != RealtimeMode::kRequire || r.refused.empty();
  return r;
}

}  // namespace avaloha::host
