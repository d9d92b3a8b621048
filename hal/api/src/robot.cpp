// Names of the HAL enums and the monotonic clock.
#include <time.h>

#include <cerrno>

#include "hal/robot.hpp"

namespace avaloha::hal {

const char* arm_state_name(ArmState s) noexcept {
  switch (s) {
    case ArmState::kUnconfigured:
      return "unconfigured";
    case ArmState::kInactive:
      return "inactive";
    case ArmState::kActive:
      return "active";
    case ArmState::kFaulted:
      return "faulted";
  }
  return "?";
}

const char* io_status_name(IoStatus s) noexcept {
  switch (s) {
    case IoStatus::kOk:
      return "ok";
    case IoStatus::kStale:
      return "stale";
    case IoStatus::kFault:
      return "fault";
    case IoStatus::kNotReady:
      return "not ready";
  }
  return "?";
}

std::int64_t MonotonicClock::now_ns() const noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

WaitResult MonotonicClock::sleep_until(std::int64_t deadline_ns) noexcept {
  if (now_ns() >= deadline_ns) return WaitResult::kLate;
  timespec ts{};
  ts.tv_sec = deadline_ns / 1000000000;
  ts.tv_nsec = deadline_ns % 1000000000;
  int rc = 0;
  while ((rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr)) == EINTR) {
  }
  return rc == 0 ? WaitResult::kOnTime : WaitResult::kFailed;
}

}  // namespace avaloha::hal
