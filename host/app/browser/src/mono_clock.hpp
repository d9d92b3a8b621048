// The one clock every timing of the browser path is on: CLOCK_MONOTONIC (steady_clock), in ns.
#pragma once

#include <chrono>
#include <cstdint>

namespace avaloha::app::browser::detail {

inline std::int64_t mono_ns() noexcept {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

}  // namespace avaloha::app::browser::detail
