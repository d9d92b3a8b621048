// Google Benchmark reporter that prints each figure next to its reference as a ratio: a
// benchmark sets counters named ref_<what>_ns (the reference per iteration, in ns).
#pragma once

#include <benchmark/benchmark.h>

#include <cstdio>
#include <string>
#include <vector>

namespace avaloha::bench {

class RatioReporter : public benchmark::ConsoleReporter {
 public:
  // With --benchmark_repetitions=N (and --benchmark_enable_random_interleaving=true, so each
  // benchmark's repetitions and the references measured inside them are spread over the run),
  // the rows are the medians, with the coefficient of variation as the spread.
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const auto& r : runs) {
      if (r.error_occurred) continue;
      const bool median = r.run_type == Run::RT_Aggregate && r.aggregate_name == "median";
      if (r.run_type != Run::RT_Iteration && !median) continue;
      if (r.run_type == Run::RT_Iteration && r.repetitions > 1) continue;  // their median comes
      const double ns = r.GetAdjustedRealTime() * to_ns(r.time_unit);
      for (const auto& [name, c] : r.counters) {
        if (name.rfind("ref_", 0) != 0) continue;
        rows_.push_back({r.run_name.str(), name.substr(4, name.size() - 7), ns, c.value,
                         median ? r.repetitions : 1});
      }
    }
    for (const auto& r : runs)
      if (r.run_type == Run::RT_Aggregate && r.aggregate_name == "cv")
        for (auto& row : rows_)
          if (row.bench == r.run_name.str() && row.cv < 0) row.cv = 100.0 * r.real_accumulated_time;
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    if (rows_.empty()) return;
    std::printf("\n%-44s %14s %8s %-16s %14s %10s\n", "benchmark", "measured", "cv", "reference",
                "ref value", "ratio");
    for (const auto& r : rows_) {
      char cv[16] = "-";
      if (r.cv >= 0) std::snprintf(cv, sizeof cv, "%.1f %%", r.cv);
      std::printf("%-44s %11.3f us %8s %-16s %11.2f us %10.3g\n", r.bench.c_str(), r.ns / 1e3, cv,
                  r.ref.c_str(), r.ref_ns / 1e3, r.ns / r.ref_ns);
    }
    std::printf("(ratio = measured / reference; below 1 means faster than the reference%s)\n",
                rows_.front().repetitions > 1
                    ? "; medians of the repetitions, cv = their coefficient of variation"
                    : "");
  }

 private:
  static double to_ns(benchmark::TimeUnit u) {
    switch (u) {
      case benchmark::kNanosecond:
        return 1.0;
      case benchmark::kMicrosecond:
        return 1e3;
      case benchmark::kMillisecond:
        return 1e6;
      case benchmark::kSecond:
        return 1e9;
    }
    return 1.0;
  }
  struct Row {
    std::string bench, ref;
    double ns, ref_ns;
    std::int64_t repetitions = 1;
    double cv = -1;  // percent, when repetitions give one
  };
  std::vector<Row> rows_;
};

}  // namespace avaloha::bench

#define AVALOHA_BENCHMARK_MAIN()                                      \
  int main(int argc, char** argv) {                                   \
    benchmark::Initialize(&argc, argv);                               \
    if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1; \
    avaloha::bench::RatioReporter reporter;                           \
    benchmark::RunSpecifiedBenchmarks(&reporter);                     \
    benchmark::Shutdown();                                            \
    return 0;                                                         \
  }
