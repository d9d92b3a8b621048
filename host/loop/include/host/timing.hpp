// Preallocated timing instruments of the host loop: log-binned histograms per tick stage with
// p50 / p99 / max, and the loop's overrun count.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>

namespace avaloha::host {

// 100 ns .. 10 s in 20 bins per decade (12 % wide): fixed memory, O(1) add, no allocation.
class Histogram {
 public:
  static constexpr int kBinsPerDecade = 20;
  static constexpr int kDecades = 8;
  static constexpr int kBins = kBinsPerDecade * kDecades + 2;  // + under / over

  void add(std::int64_t ns) noexcept;
  std::int64_t count() const noexcept { return count_; }
  std::int64_t max() const noexcept { return max_; }
  std::int64_t min() const noexcept { return count_ ? min_ : 0; }
  double mean() const noexcept { return count_ ? static_cast<double>(sum_) / count_ : 0.0; }
  // Upper edge of the bin holding the p-quantile (0..1), capped at the largest sample.
  std::int64_t percentile(double p) const noexcept;
  // For plots: bin 0 is below 100 ns, bin kBins - 1 above 10 s.
  std::int64_t bin_count(int i) const noexcept { return bins_[i]; }
  static double bin_upper_ns(int i) noexcept;

 private:
  std::array<std::int64_t, kBins> bins_{};
  std::int64_t count_ = 0, sum_ = 0, max_ = 0, min_ = INT64_MAX;
};

enum class Stage : std::uint8_t {
  kRead,      // all arms' joint state
  kCameras,   // latest frame of every camera
  kDecide,    // the controller
  kIk,        // Cartesian targets solved into joints
  kSafety,    // limits, step clamp, watchdog, NaN check
  kWrite,     // all arms' targets
  kRecord,    // hand-off to the recorder / telemetry
  kWork,      // read .. record: the tick's own cost
  kWait,      // sleeping to the deadline (simulation: stepping the world and rendering)
  kInterval,  // start of tick to start of the next one
  kJitter,    // |interval - period|
  // Ticks whose command answers an operator's input (Command::input_ns): how long the input
  // waited for its tick, and from its arrival until every arm was written.
  kInputWait,
  kInputToWrite,
  // Every tick: from the latch (the controller takes its inputs) until every arm was written.
  kLatchToWrite,
  // Ticks an operator takes an arm over (Command::engage_ns): the engaging input's arrival until
  // every arm was written, the operator's first command among them.
  kEngageToWrite,
  kCount
};
inline constexpr int kStageCount = static_cast<int>(Stage::kCount);
std::string_view stage_name(Stage s) noexcept;

struct LoopTiming {
  std::array<Histogram, kStageCount> stages{};
  std::int64_t ticks = 0;
  std::int64_t overruns = 0;       // deadlines missed (hardware) or sleeps that failed
  std::int64_t skipped_ticks = 0;  // periods dropped to catch up instead of bursting
  Histogram& operator[](Stage s) noexcept { return stages[static_cast<int>(s)]; }
  const Histogram& operator[](Stage s) const noexcept { return stages[static_cast<int>(s)]; }
};

}  // namespace avaloha::host
