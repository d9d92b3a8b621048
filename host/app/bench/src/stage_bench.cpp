#include "app/stage_bench.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "hal/dxl_arm.hpp"
#include "host/timed_io.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct Row {
  std::string name;
  const host::Histogram* hist;
  double reference_ns;  // 0: none
  std::string reference;
};

// Per-tick deltas of the simulation's physics and render time (cumulative counters).
class SimCostSink final : public host::TickSink {
 public:
  explicit SimCostSink(const sim::SimRobot* sim) : sim_(sim) {}
  void on_tick(const host::TickRecord&) noexcept override {
    if (!sim_) return;
    const auto physics = sim_->physics_ns(), render = sim_->render_ns();
    if (started_) {
      physics_.add(physics - last_physics_);
      if (render > 0) render_.add(render - last_render_);
    }
    started_ = true;
    last_physics_ = physics;
    last_render_ = render;
  }
  const host::Histogram& physics() const { return physics_; }
  const host::Histogram& render() const { return render_; }

 private:
  const sim::SimRobot* sim_;
  bool started_ = false;
  std::int64_t last_physics_ = 0, last_render_ = 0;
  host::Histogram physics_, render_;
};

class StageBench final : public SessionHooks {
 public:
  explicit StageBench(std::string out) : out_(std::move(out)) {}

  void wrap(Backend& b) override {
    backend_ = std::string(name_of(b.kind));
    period_ns_ = b.period_s * 1e9;
    for (std::size_t i = 0; i < b.arms.size(); ++i) {
      arms_.push_back(std::make_unique<host::TimedArm>(*b.arms[i], wall_));
      // On hil and dxl the arms are the DxlArms, in order: their wire time is the reference.
      dxl_.push_back(i < b.dxl_arms.size() ? b.dxl_arms[i].get() : nullptr);
      b.arms[i] = arms_.back().get();
    }
    for (auto*& c : b.cameras) {
      cameras_.push_back(std::make_unique<host::TimedCamera>(*c, wall_, *b.clock));
      c = cameras_.back().get();
    }
    sim_sink_ = std::make_unique<SimCostSink>(b.sim.get());
  }

  host::TickSink* sink() override { return sim_sink_.get(); }

  void report(const host::Loop& loop, const std::string& controller, json& report) override {
    const auto& t = loop.timing();
    const std::string period = "period " + fmt_us(period_ns_);
    std::vector<Row> rows;
    const bool bus = backend_ != "sim";
    for (std::size_t i = 0; i < arms_.size(); ++i) {
      const std::string arm(arms_[i]->name());
      const double wire_r = dxl_[i] ? static_cast<double>(dxl_[i]->read_wire_ns()) : 0.0;
      const double wire_w = dxl_[i] ? static_cast<double>(dxl_[i]->write_wire_ns()) : 0.0;
      rows.push_back({(bus ? "bus read " : "arm read ") + arm, &arms_[i]->reads(), wire_r,
                      wire_r > 0 ? "wire " + fmt_us(wire_r) : ""});
      rows.push_back({(bus ? "bus write " : "arm write ") + arm, &arms_[i]->writes(), wire_w,
                      wire_w > 0 ? "wire " + fmt_us(wire_w) : ""});
    }
    // The tick's whole bus stage: with parallel buses the slowest bus is its floor, one after
    // another the sum of the wires.
    double slowest_r = 0, slowest_w = 0, sum_r = 0, sum_w = 0;
    json wire = json::array();
    for (std::size_t i = 0; i < arms_.size(); ++i) {
      if (!dxl_[i]) continue;
      const double r = static_cast<double>(dxl_[i]->read_wire_ns());
      const double w = static_cast<double>(dxl_[i]->write_wire_ns());
      slowest_r = std::max(slowest_r, r);
      slowest_w = std::max(slowest_w, w);
      sum_r += r;
      sum_w += w;
      const double baud = dxl_[i]->bus() ? static_cast<double>(dxl_[i]->bus()->baud()) : 0.0;
      // 10 bits a byte on the wire (start, 8 data, stop).
      wire.push_back({{"arm", std::string(arms_[i]->name())},
                      {"baud", baud},
                      {"read_bytes", std::llround(r * baud / 1e10)},
                      {"write_bytes", std::llround(w * baud / 1e10)},
                      {"read_wire_us", r / 1e3},
                      {"write_wire_us", w / 1e3}});
    }
    const bool parallel = loop.bus_workers() > 0;
    const double ref_r = parallel ? slowest_r : sum_r, ref_w = parallel ? slowest_w : sum_w;
    const std::string how = parallel ? "slowest wire " : "sum of wires ";
    if (ref_r > 0) {
      rows.push_back(
          {"bus stage: all arms read", &t[host::Stage::kRead], ref_r, how + fmt_us(ref_r)});
      rows.push_back(
          {"bus stage: all arms written", &t[host::Stage::kWrite], ref_w, how + fmt_us(ref_w)});
    }
    rows.push_back({"ik", &t[host::Stage::kIk], period_ns_, period});
    rows.push_back({"decide (" + controller + ")", &t[host::Stage::kDecide], period_ns_, period});
    // An operator's input (teleop): waiting for its tick, then until every arm was written.
    rows.push_back({"input wait for its tick", &t[host::Stage::kInputWait], period_ns_, period});
    rows.push_back(
        {"input received -> bus written", &t[host::Stage::kInputToWrite], period_ns_, period});
    rows.push_back({"latch -> bus written", &t[host::Stage::kLatchToWrite], period_ns_, period});
    rows.push_back(
        {"engage (takeover) -> bus written", &t[host::Stage::kEngageToWrite], period_ns_, period});
    for (const auto& c : cameras_)
      rows.push_back({"frame age " + std::string(c->name()), &c->ages(), period_ns_, period});
    rows.push_back({"cameras latest()", &t[host::Stage::kCameras], period_ns_, period});
    rows.push_back({"render (sim)", &sim_sink_->render(), period_ns_, period});
    rows.push_back({"physics (sim)", &sim_sink_->physics(), period_ns_, period});
    rows.push_back({"record hand-off", &t[host::Stage::kRecord], period_ns_, period});
    rows.push_back({"tick work", &t[host::Stage::kWork], period_ns_, period});
    rows.push_back({"wait / step", &t[host::Stage::kWait], period_ns_, period});
    rows.push_back({"interval", &t[host::Stage::kInterval], period_ns_, period});
    rows.push_back({"jitter", &t[host::Stage::kJitter], period_ns_, period});
    rows.erase(
        std::remove_if(rows.begin(), rows.end(), [](const Row& r) { return r.hist->count() == 0; }),
        rows.end());

    json table = json::array();
    for (const auto& r : rows) {
      const double p99 = static_cast<double>(r.hist->percentile(0.99));
      table.push_back({{"stage", r.name},
                       {"count", r.hist->count()},
                       {"p50_us", r.hist->percentile(0.5) / 1e3},
                       {"p99_us", p99 / 1e3},
                       {"max_us", r.hist->max() / 1e3},
                       {"mean_us", r.hist->mean() / 1e3},
                       {"reference", r.reference},
                       {"reference_us", r.reference_ns / 1e3},
                       {"p99_over_reference", r.reference_ns > 0 ? p99 / r.reference_ns : 0.0}});
    }
    const auto plot = (fs::path(out_) / "bench.png").string();
    draw(rows, plot);
    report["bench"] = {{"rows", table},
                       {"plot", plot},
                       {"parallel_buses", parallel},
                       {"bus_workers", loop.bus_workers()},
                       {"wire", wire},
                       {"wire_read_slowest_us", slowest_r / 1e3},
                       {"wire_read_sum_us", sum_r / 1e3},
                       {"wire_write_slowest_us", slowest_w / 1e3},
                       {"wire_write_sum_us", sum_w / 1e3}};
    std::ofstream(fs::path(out_) / "bench.json") << report.dump(2) << "\n";
  }

 private:
  static std::string fmt_us(double ns) { return format_duration_ns(ns); }
  // One strip per row: the histogram on a log time axis (1 us .. 1 s), the reference in red.
  void draw(const std::vector<Row>& rows, const std::string& path) const {
    const int w = 900, strip = 46, left = 210, right = 20, top = 30;
    const int h = top + strip * static_cast<int>(rows.size()) + 40;
    cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
    const double lo = 3.0, hi = 9.0;  // log10 ns: 1 us .. 1 s
    auto px = [&](double ns) {
      const double x = (std::log10(std::max(ns, 1.0)) - lo) / (hi - lo);
      return left + static_cast<int>(std::clamp(x, 0.0, 1.0) * (w - left - right));
    };
    cv::putText(img, "avaloha bench: " + backend_ + ", time per tick (log), red: reference",
                {10, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const auto& r = rows[i];
      const int y0 = top + strip * static_cast<int>(i), y1 = y0 + strip - 6;
      cv::rectangle(img, {left, y0}, {w - right, y1}, cv::Scalar(220, 220, 220), 1);
      cv::putText(img, r.name, {8, y1 - 14}, cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(0, 0, 0), 1,
                  cv::LINE_AA);
      std::int64_t peak = 1;
      for (int b = 0; b < host::Histogram::kBins; ++b)
        peak = std::max(peak, r.hist->bin_count(b));
      for (int b = 0; b < host::Histogram::kBins; ++b) {
        if (!r.hist->bin_count(b)) continue;
        const double upper = host::Histogram::bin_upper_ns(b);
        const double lower = b == 0 ? 1.0 : host::Histogram::bin_upper_ns(b - 1);
        const int height = std::max(
            1, static_cast<int>(static_cast<double>(r.hist->bin_count(b)) / peak * (strip - 10)));
        cv::rectangle(img, {px(lower), y1 - height}, {std::max(px(upper) - 1, px(lower)), y1},
                      cv::Scalar(180, 110, 30), cv::FILLED);
      }
      if (r.reference_ns > 0)
        cv::line(img, {px(r.reference_ns), y0}, {px(r.reference_ns), y1}, cv::Scalar(0, 0, 220), 2);
    }
    const int ya = top + strip * static_cast<int>(rows.size()) + 12;
    for (const auto& [ns, label] :
         {std::pair{1e3, "1 us"}, std::pair{1e4, "10 us"}, std::pair{1e5, "100 us"},
          std::pair{1e6, "1 ms"}, std::pair{1e7, "10 ms"}, std::pair{1e8, "100 ms"},
          std::pair{1e9, "1 s"}}) {
      cv::line(img, {px(ns), top}, {px(ns), ya - 8}, cv::Scalar(235, 235, 235), 1);
      cv::putText(img, label, {px(ns) - 14, ya + 6}, cv::FONT_HERSHEY_SIMPLEX, 0.38,
                  cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    }
    try {
      cv::imwrite(path, img);
    } catch (const cv::Exception&) {
      // the table and bench.json are what matter; a plot that cannot be written is skipped
    }
  }

  std::string out_;
  std::string backend_;
  double period_ns_ = 0;
  hal::MonotonicClock wall_;
  std::vector<std::unique_ptr<host::TimedArm>> arms_;
  std::vector<hal::DxlArm*> dxl_;
  std::vector<std::unique_ptr<host::TimedCamera>> cameras_;
  std::unique_ptr<SimCostSink> sim_sink_;
};

}  // namespace

std::string format_duration_ns(double ns) {
  char b[32];
  if (ns >= 1e6)
    std::snprintf(b, sizeof b, "%.2f ms", ns / 1e6);
  else
    std::snprintf(b, sizeof b, "%.1f us", ns / 1e3);
  return b;
}

std::unique_ptr<SessionHooks> make_stage_bench(const std::string& out_dir) {
  return std::make_unique<StageBench>(out_dir);
}

RunConfig bench_run_config(json cfg, const std::string& config_path, double duration_s,
                           double rate_hz, std::string out) {
  if (!cfg.is_object()) throw ConfigError(config_path + " must be a JSON object");
  // The backend the config names (a wrong name is refused by from_json below, by key).
  const BackendKind kind =
      cfg.contains("backend") && cfg["backend"].is_string()
          ? parse_name<BackendKind>(cfg["backend"].get<std::string>()).value_or(BackendKind::kSim)
          : BackendKind::kSim;
  if (!(duration_s > 0 && duration_s <= 3600))
    throw ConfigError("--duration-s must be in (0, 3600]");
  double period_ms = kind == BackendKind::kDxl ? 20.0 : 40.0;
  if (cfg.contains("period_ms") && cfg["period_ms"].is_number())
    period_ms = cfg["period_ms"].get<double>();
  if (rate_hz > 0) {
    if (kind == BackendKind::kSim && std::fabs(1000.0 / rate_hz - 40.0) > 1e-9)
      throw ConfigError(
          "--rate-hz: the sim backend runs at the model's control period (25 Hz); use the hil "
          "or dxl backend for another rate");
    if (rate_hz > 2000) throw ConfigError("--rate-hz must be at most 2000");
    period_ms = 1000.0 / rate_hz;
    if (kind != BackendKind::kSim) cfg["period_ms"] = period_ms;
  }
  cfg["ticks"] = std::max<std::int64_t>(2, std::llround(duration_s * 1000.0 / period_ms));
  if (!cfg.contains("controller")) cfg["controller"] = {{"type", "hold"}};
  if (!out.empty()) cfg["out"] = out;
  if (!cfg.contains("out")) cfg["out"] = "out/bench";
  if (!cfg["out"].is_string()) throw ConfigError(config_path + ": 'out' must be a folder name");
  out = cfg["out"].get<std::string>();
  if (cfg.contains("record") && cfg["record"].contains("episode") && !out.empty())
    cfg["record"]["episode"] = (fs::path(out) / "episode_{n}.hdf5").string();
  if (cfg.contains("telemetry") && cfg["telemetry"].is_object() && cfg["telemetry"].contains("log"))
    cfg["telemetry"]["log"] = (fs::path(out) / "telemetry_{n}.lcmlog").string();
  fs::create_directories(out);
  return RunConfig::from_json(cfg, config_path);
}

}  // namespace avaloha::app
