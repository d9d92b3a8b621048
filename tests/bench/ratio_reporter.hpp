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
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const auto& r : runs) {
      if (r.error_occurred || r.run_type != Run::RT_Iteration) continue;
      const double ns = r.GetAdjustedRealTime() * to_ns(r.time_unit);
      for (const auto& [name, c] : r.counters) {
        if (name.rfind("ref_", 0) != 0) continue;
        rows_.push_back({r.benchmark_name(), name.substr(4, name.size() - 7), ns, c.value});
      }
    }
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    if (rows_.empty()) return;
    std::printf("\n%-44s %14s %-16s %14s %10s\n", "benchmark", "measured", "reference", "ref value",
                "ratio");
    for (const auto& r : rows_) {
      std::printf("%-44s %11.3f us %-16s %11.2f us %10.3g\n", r.bench.c_str(), r.ns / 1e3,
                  r.ref.c_str(), r.ref_ns / 1e3, r.ns / r.ref_ns);
    }
    std::printf("(ratio = measured / reference; below 1 means faster than the reference)\n");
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
