// Log-binned histograms for the loop's timing.
#include <algorithm>
#include <cmath>

#include "host/timing.hpp"

namespace avaloha::host {

namespace {
// Lower edge of bin b (b >= 1): 100 ns * 10^((b-1)/20).
double edge(int b) {
  return 100.0 * std::pow(10.0, static_cast<double>(b - 1) / Histogram::kBinsPerDecade);
}
}  // namespace

void Histogram::add(std::int64_t ns) noexcept {
  int b = 0;
  if (ns >= 100) {
    b = 1 +
        static_cast<int>(std::floor(std::log10(static_cast<double>(ns) / 100.0) * kBinsPerDecade));
    b = std::min(b, kBins - 1);
  }
  ++bins_[b];
  ++count_;
  sum_ += ns;
  max_ = std::max(max_, ns);
  min_ = std::min(min_, ns);
}

std::int64_t Histogram::percentile(double p) const noexcept {
  if (count_ == 0) return 0;
  const auto rank = static_cast<std::int64_t>(std::ceil(std::clamp(p, 0.0, 1.0) * count_));
  std::int64_t seen = 0;
  for (int b = 0; b < kBins; ++b) {
    seen += bins_[b];
    if (seen >= std::max<std::int64_t>(rank, 1)) {
      const double upper = b == 0 ? 100.0 : edge(b + 1);
      return std::min(static_cast<std::int64_t>(upper), max_);
    }
  }
  return max_;
}

double Histogram::bin_upper_ns(int i) noexcept {
  return i == 0 ? 100.0 : edge(i + 1);
}

std::string_view stage_name(Stage s) noexcept {
  switch (s) {
    case Stage::kRead:
      return "read";
    case Stage::kCameras:
      return "cameras";
    case Stage::kDecide:
      return "decide";
    case Stage::kIk:
      return "ik";
    case Stage::kSafety:
      return "safety";
    case Stage::kWrite:
      return "write";
    case Stage::kRecord:
      return "record";
    case Stage::kWork:
      return "tick_work";
    case Stage::kWait:
      return "wait";
    case Stage::kInputWait:
      return "input_wait";
    case Stage::kInputToWrite:
      return "input_to_write";
    case Stage::kLatchToWrite:
      return "latch_to_write";
    case Stage::kEngageToWrite:
      return "engage_to_write";
    case Stage::kInterval:
      return "interval";
    case Stage::kJitter:
      return "jitter";
    case Stage::kCount:
      break;
  }
  return "?";
}

}  // namespace avaloha::host
