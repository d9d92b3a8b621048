// The sweep's report: the paper's table (per task and configuration, each stage's success rate
// with a 95 % interval) as Markdown, CSV and one plot per task, and what the sweep cost.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/dataset.hpp"
#include "app/run_config.hpp"
#include "app/sweep.hpp"
#include "hal/json_file.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

struct Cell {
  std::string task, configuration, variant;
  std::string label;               // the row's name: the configuration, and the round
  std::int64_t demonstrated = -1;  // the expert's ticks it learnt from (-1: not known yet)
  bool present = false;
  int episodes = 0;
  std::vector<int> successes;  // per stage: rollouts whose best stage reached it
};

// "AV", "AV DAgger round 1", "AV BC matched to round 1".
std::string label_of(const std::string& configuration, const std::string& variant) {
  if (variant.rfind("dagger", 0) == 0) return configuration + " DAgger round " + variant.substr(6);
  if (variant.rfind("bc", 0) == 0)
    return configuration + " BC matched to round " + variant.substr(2);
  return configuration;
}

std::string pct(double v) {
  char b[16];
  std::snprintf(b, sizeof b, "%.0f", v);
  return b;
}

bool plot_task(const std::string& task, const std::vector<std::string>& stages,
               const std::vector<Cell>& cells, const std::string& path) {
  const int groups = static_cast<int>(cells.size());
  const int per = static_cast<int>(stages.size());
  const int bar = 14, group_w = std::max(110, per * bar + 40);
  const int w = std::max({90 + group_w * std::max(1, groups), 90 + 110 * per, 620}), h = 420,
            base = h - 90, top = 50;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar colours[] = {{180, 110, 30}, {40, 140, 240}, {60, 170, 60},
                                {160, 60, 160}, {30, 30, 200},  {120, 120, 120}};
  cv::putText(img, "avaloha sweep: " + task + ", % of episodes reaching each stage (95 % CI)",
              {10, 22}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  for (int g = 0; g <= 100; g += 25) {
    const int y = base - (base - top) * g / 100;
    cv::line(img, {60, y}, {w - 10, y}, cv::Scalar(225, 225, 225), 1);
    cv::putText(img, std::to_string(g), {25, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
  }
  for (int c = 0; c < groups; ++c) {
    const int x0 = 75 + group_w * c;
    const auto& cell = cells[static_cast<std::size_t>(c)];
    for (int s = 0; s < per && cell.present; ++s) {
      const int k = cell.successes[static_cast<std::size_t>(s)];
      const double p = 100.0 * k / std::max(1, cell.episodes);
      const auto [lo, hi] = wilson_interval(k, cell.episodes);
      auto y_of = [&](double v) { return base - static_cast<int>((base - top) * v / 100.0); };
      const int x = x0 + s * bar;
      cv::rectangle(img, {x, y_of(p)}, {x + bar - 2, base}, colours[s % 6], cv::FILLED);
      cv::line(img, {x + bar / 2 - 1, y_of(lo)}, {x + bar / 2 - 1, y_of(hi)}, cv::Scalar(0, 0, 0),
               1);
    }
    cv::putText(img, cell.label, {x0, base + 18 + 16 * (c % 2)}, cv::FONT_HERSHEY_SIMPLEX, 0.35,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  for (int s = 0; s < per; ++s)
    cv::putText(img, stages[static_cast<std::size_t>(s)], {75 + 110 * s, h - 20},
                cv::FONT_HERSHEY_SIMPLEX, 0.42, colours[s % 6], 1, cv::LINE_AA);
  try {
    return cv::imwrite(path, img);
  } catch (const cv::Exception&) {
    return false;
  }
}

// DAgger rounds: per stage a panel of success against the demonstrated ticks learnt from, one
// line through the DAgger rounds and one through behaviour cloning at the matched ticks, both
// from the cell's own policy (round 0), with 95 % intervals.
bool plot_rounds(const std::string& task, const std::vector<std::string>& stages,
                 const std::vector<Cell>& cells, const std::string& path) {
  const int per = static_cast<int>(stages.size());
  const int pw = 250, ph = 230, left = 45, top = 50, w = 20 + per * pw, h = top + ph + 70;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(img,
              "avaloha sweep: " + task +
                  ", DAgger rounds (orange) vs BC at the same demonstrated ticks (blue)",
              {10, 22}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  std::int64_t lo_ticks = -1, hi_ticks = 0;
  for (const auto& c : cells)
    if (c.present && c.demonstrated >= 0) {
      lo_ticks = lo_ticks < 0 ? c.demonstrated : std::min(lo_ticks, c.demonstrated);
      hi_ticks = std::max(hi_ticks, c.demonstrated);
    }
  if (lo_ticks < 0) return false;
  const double span = std::max<double>(1.0, static_cast<double>(hi_ticks - lo_ticks));
  const cv::Scalar dagger(30, 120, 240), bc(200, 110, 30), grid(225, 225, 225), ink(0, 0, 0);
  for (int s = 0; s < per; ++s) {
    const int x0 = 10 + s * pw + left, x1 = 10 + (s + 1) * pw - 10, y0 = top, y1 = top + ph;
    auto xy = [&](std::int64_t ticks, double pct) {
      return cv::Point(x0 + static_cast<int>((x1 - x0) * (ticks - lo_ticks) / span),
                       y1 - static_cast<int>((y1 - y0) * pct / 100.0));
    };
    for (int g = 0; g <= 100; g += 25) {
      cv::line(img, xy(lo_ticks, g), xy(hi_ticks, g), grid, 1);
      cv::putText(img, std::to_string(g), {x0 - 30, xy(lo_ticks, g).y + 4},
                  cv::FONT_HERSHEY_SIMPLEX, 0.35, ink, 1);
    }
    cv::putText(img, stages[static_cast<std::size_t>(s)], {x0, y0 - 8}, cv::FONT_HERSHEY_SIMPLEX,
                0.45, ink, 1, cv::LINE_AA);
    cv::putText(img, std::to_string(lo_ticks), {x0 - 10, y1 + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.33,
                ink, 1);
    cv::putText(img, std::to_string(hi_ticks), {x1 - 40, y1 + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.33,
                ink, 1);
    for (const bool is_dagger : {true, false}) {
      std::vector<std::pair<std::int64_t, const Cell*>> line;
      for (const auto& c : cells)
        if (c.present && c.demonstrated >= 0 &&
            (c.variant.empty() || c.variant.rfind(is_dagger ? "dagger" : "bc", 0) == 0))
          line.emplace_back(c.demonstrated, &c);
      std::sort(line.begin(), line.end(),
                [](const auto& a, const auto& b) { return a.first < b.first; });
      const cv::Scalar colour = is_dagger ? dagger : bc;
      const int shift = is_dagger ? 3 : -3;  // the two whiskers side by side
      cv::Point prev(-1, -1);
      for (const auto& [ticks, c] : line) {
        const int k = c->successes[static_cast<std::size_t>(s)];
        const auto [lo, hi] = wilson_interval(k, c->episodes);
        cv::Point p = xy(ticks, 100.0 * k / std::max(1, c->episodes));
        p.x += shift;
        cv::line(img, {p.x, xy(ticks, lo).y}, {p.x, xy(ticks, hi).y}, colour, 1);
        cv::circle(img, p, 3, colour, cv::FILLED, cv::LINE_AA);
        if (prev.x >= 0) cv::line(img, prev, p, colour, 2, cv::LINE_AA);
        prev = p;
      }
    }
  }
  cv::putText(img, "x: demonstrated ticks learnt from; y: % of episodes reaching the stage",
              {10, h - 15}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1, cv::LINE_AA);
  try {
    return cv::imwrite(path, img);
  } catch (const cv::Exception&) {
    return false;
  }
}

}  // namespace

json write_sweep_report(const SweepSpec& s) {
  const auto units = plan_sweep(s);
  std::vector<Cell> cells;
  std::map<std::string, std::vector<std::string>> stage_names;
  for (const auto& u : units) {
    if (u.stage != "eval") continue;
    Cell c;
    c.task = u.task;
    c.configuration = u.configuration;
    c.variant = u.variant;
    c.label = label_of(u.configuration, u.variant);
    try {  // what the policy learnt from, where those folders are there yet
      c.demonstrated = 0;
      for (const auto& d : u.datasets)
        c.demonstrated += demonstrated_ticks(d);
    } catch (const ConfigError&) {
      c.demonstrated = -1;
    }
    const auto path = fs::path(u.dir) / "eval.json";
    if (unit_state(s, u) == UnitState::kDone && fs::exists(path)) {
      const auto j = hal::read_json_file(path.string(), "evaluation report");
      try {
        const auto stages = j.at("stages").get<std::vector<std::string>>();
        stage_names[u.task] = stages;
        c.episodes = j.at("episodes").get<int>();
        c.successes.assign(stages.size(), 0);
        for (const auto& r : j.at("rollouts"))
          for (int k = 0; k < r.at("best_stage").get<int>() && k < static_cast<int>(stages.size());
               ++k)
            ++c.successes[static_cast<std::size_t>(k)];
        c.present = true;
      } catch (const json::exception& e) {
        throw ConfigError(path.string() + ": not an avaloha eval report (" + e.what() + ")");
      }
    }
    cells.push_back(c);
  }
  const fs::path dir = fs::path(s.out) / "report";
  fs::create_directories(dir);
  const bool rounds = s.dagger_rounds > 0;
  std::string md = "# " + s.name + "\n\nPer task and camera configuration: % of the evaluation " +
                   "episodes whose best stage reached each stage, [95 % Wilson interval], " +
                   "successes / episodes.\n";
  if (rounds)
    md +=
        "\nDAgger rounds: each round's policy beside plain behaviour cloning (BC) on "
        "demonstrations matched to the same demonstrated ticks (the expert's: every tick of a "
        "demonstration, the demonstrator's ticks of a DAgger episode).\n";
  std::string csv =
      "task,configuration,variant,demonstrated_ticks,stage,successes,episodes,percent,ci_low,"
      "ci_high\n";
  json rows = json::array();
  std::vector<std::string> plots;
  for (const auto& task : s.tasks) {
    const auto& stages = stage_names[task];
    md += "\n## " + task + "\n\n| configuration |" +
          std::string(rounds ? " demonstrated ticks |" : "");
    for (const auto& st : stages)
      md += " " + st + " |";
    md += rounds ? "\n|---|---|" : "\n|---|";
    for (std::size_t k = 0; k < stages.size(); ++k)
      md += "---|";
    md += "\n";
    std::vector<Cell> of_task;
    for (const auto& c : cells) {
      if (c.task != task) continue;
      of_task.push_back(c);
      md += "| " + c.label + " |";
      if (rounds)
        md += " " + (c.demonstrated < 0 ? std::string("?") : std::to_string(c.demonstrated)) + " |";
      if (!c.present) {
        for (std::size_t k = 0; k < std::max<std::size_t>(1, stages.size()); ++k)
          md += " (not evaluated) |";
        md += "\n";
        continue;
      }
      json per = json::array();
      for (std::size_t k = 0; k < stages.size(); ++k) {
        const int n = c.successes[k];
        const auto [lo, hi] = wilson_interval(n, c.episodes);
        const double p = 100.0 * n / std::max(1, c.episodes);
        md += " " + pct(p) + " [" + pct(lo) + "-" + pct(hi) + "] " + std::to_string(n) + "/" +
              std::to_string(c.episodes) + " |";
        char line[256];
        std::snprintf(line, sizeof line, "%s,%s,%s,%lld,%s,%d,%d,%.2f,%.2f,%.2f\n", task.c_str(),
                      c.configuration.c_str(), c.variant.c_str(),
                      static_cast<long long>(c.demonstrated), stages[k].c_str(), n, c.episodes, p,
                      lo, hi);
        csv += line;
        per.push_back({{"stage", stages[k]},
                       {"successes", n},
                       {"episodes", c.episodes},
                       {"percent", p},
                       {"ci", {lo, hi}}});
      }
      md += "\n";
      rows.push_back({{"task", task},
                      {"configuration", c.configuration},
                      {"variant", c.variant},
                      {"label", c.label},
                      {"demonstrated_ticks", c.demonstrated},
                      {"stages", per}});
    }
    if (!stages.empty()) {
      const auto png = (dir / (task + ".png")).string();
      if (plot_task(task, stages, of_task, png)) plots.push_back(png);
      const auto rounds_png = (dir / (task + "_dagger.png")).string();
      if (rounds && plot_rounds(task, stages, of_task, rounds_png)) plots.push_back(rounds_png);
    }
  }
  // What it cost: every finished unit's wall time x its resources, and each stage's span.
  json cost = json::object();
  const auto all_stages = sweep_stages(s);
  for (const auto& stage : all_stages) {
    double cpu_h = 0, gpu_h = 0, first = 0, last = 0;
    int n = 0;
    for (const auto& u : units) {
      if (u.stage != stage) continue;
      const auto rec = unit_record(s, u);
      if (!rec.contains("wall_s") || rec.value("stage", "") != stage) continue;
      const double wall = rec["wall_s"].get<double>();
      const int ranks = rec.value("ranks", 1);
      cpu_h += wall * rec.value("cpus", 1) * ranks / 3600.0;
      gpu_h += wall * rec.value("gpus", 0) * ranks / 3600.0;
      const double a = rec["started"].get<double>(), b = rec["finished"].get<double>();
      first = n == 0 ? a : std::min(first, a);
      last = n == 0 ? b : std::max(last, b);
      ++n;
    }
    cost[stage] = {{"units", n},
                   {"cpu_hours", cpu_h},
                   {"gpu_hours", gpu_h},
                   {"wall_s", n > 0 ? last - first : 0.0}};
  }
  md +=
      "\n## Cost\n\n| stage | units | CPU-hours | GPU-hours | wall time |\n|---|---|---|---|---|\n";
  for (const auto& stage : all_stages) {
    if (stage == "report") continue;
    const auto& c = cost[stage];
    char line[200];
    std::snprintf(line, sizeof line, "| %s | %d | %.2f | %.2f | %.1f min |\n", stage.c_str(),
                  c["units"].get<int>(), c["cpu_hours"].get<double>(), c["gpu_hours"].get<double>(),
                  c["wall_s"].get<double>() / 60.0);
    md += line;
  }
  auto write = [](const fs::path& p, const std::string& text) {
    std::ofstream f(p);
    f << text;
    f.close();
    if (!f) throw std::runtime_error(p.string() + ": write failed (disk full?)");
  };
  write(dir / "table.md", md);
  write(dir / "table.csv", csv);
  json report = {{"sweep", s.file},
                 {"name", s.name},
                 {"cells", rows},
                 {"cost", cost},
                 {"plots", plots},
                 {"table", (dir / "table.md").string()},
                 {"csv", (dir / "table.csv").string()}};
  write(dir / "report.json.tmp", report.dump(2) + "\n");
  fs::rename(dir / "report.json.tmp", dir / "report.json");
  report["markdown"] = md;
  return report;
}

}  // namespace avaloha::app
