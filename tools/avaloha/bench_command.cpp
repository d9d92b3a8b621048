// `avaloha bench --config FILE`: the latency of every stage a tick passes through on the configured
// backend, for a chosen duration and rate (app/stage_bench.hpp); prints the table of p50 / p99 /
// max against the limit each is compared with, and says where the JSON and the plot are.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>

#include "app/stage_bench.hpp"
#include "common.hpp"
#include "hal/json_file.hpp"
#include "run_command.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string fmt_us(double ns) {
  return app::format_duration_ns(ns);
}

void print_bench(const json& report) {
  const auto& bench = report["bench"];
  const double period_ms = report.value("period_ms", 0.0);
  char rate[32];
  std::snprintf(rate, sizeof rate, "%.0f Hz", period_ms > 0 ? 1000.0 / period_ms : 0.0);
  std::cout << "avaloha bench: " << report.value("backend", std::string("?")) << ", "
            << report.value("ticks", 0) << " ticks at " << rate << " ("
            << report.value("controller", std::string("?")) << "), overruns "
            << report.value("overruns", 0)
            << "\n  stage                          p50        p99        max       mean   "
               "reference        p99/ref\n";
  for (const auto& r : bench["rows"]) {
    char ratio[32] = "";
    if (r["reference_us"].get<double>() > 0)
      std::snprintf(ratio, sizeof ratio, "x%.2f", r["p99_over_reference"].get<double>());
    char line[200];
    std::snprintf(line, sizeof line, "  %-26s %10s %10s %10s %10s   %-16s %s\n",
                  r["stage"].get<std::string>().c_str(),
                  fmt_us(r["p50_us"].get<double>() * 1e3).c_str(),
                  fmt_us(r["p99_us"].get<double>() * 1e3).c_str(),
                  fmt_us(r["max_us"].get<double>() * 1e3).c_str(),
                  fmt_us(r["mean_us"].get<double>() * 1e3).c_str(),
                  r["reference"].get<std::string>().c_str(), ratio);
    std::cout << line;
  }
  std::cout << "  p50/p99 are upper bin edges (bins 12 % wide); mean is exact\n  wrote "
            << bench["plot"].get<std::string>() << " and bench.json beside it\n";
}

// The library's bench hooks, and the table printed once the session has reported.
class PrintedBench final : public app::SessionHooks {
 public:
  PrintedBench(const std::string& out, bool as_json)
      : inner_(app::make_stage_bench(out)), json_(as_json) {}
  void wrap(app::Backend& b) override { inner_->wrap(b); }
  host::TickSink* sink() override { return inner_->sink(); }
  void report(const host::Loop& loop, const std::string& controller, json& report) override {
    inner_->report(loop, controller, report);
    if (!json_ && report.value("ticks", 0) > 0) print_bench(report);
  }

 private:
  std::unique_ptr<app::SessionHooks> inner_;
  bool json_;
};

int bench(const std::string& config_path, double duration_s, double rate_hz, const std::string& out,
          bool as_json) {
  json cfg;
  try {
    cfg = hal::read_json_file(config_path, "--config");
  } catch (const hal::JsonFileError& e) {
    throw UsageError(e.what());
  }
  const auto rc = app::bench_run_config(cfg, config_path, duration_s, rate_hz, out);
  fs::create_directories(rc.out);
  PrintedBench hooks(rc.out, as_json);
  return run_session(rc, config_path, as_json, &hooks, false);
}

}  // namespace

std::unique_ptr<app::SessionHooks> make_bench_hooks(const std::string& out, bool as_json) {
  return std::make_unique<PrintedBench>(out, as_json);
}

void register_bench(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto duration = std::make_shared<double>(10.0);
  auto rate = std::make_shared<double>(0.0);
  auto js = std::make_shared<bool>(false);
  auto* b = app.add_subcommand("bench", summary("bench"));
  b->add_option("--config", *config, "a run config (tools/configs/), e.g. bench_av_arm.json")
      ->required();
  b->add_option("--duration-s", *duration, "how long to run")->capture_default_str();
  b->add_option("--rate-hz", *rate, "tick rate (default: the config's period_ms)");
  b->add_option("--out", *out,
                "folder for bench.json, bench.png, timing.json (default: config's out)");
  b->add_flag("--json", *js, "print the report (with the bench table) as JSON");
  b->callback([=] {
    run_subcommand("bench", [&] { return bench(*config, *duration, *rate, *out, *js); });
  });
}

}  // namespace avaloha::cli
