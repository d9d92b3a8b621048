// The loop's stage histograms as a report: JSON (p50 / p99 / max / mean, us) and a printed table.
#pragma once

#include <cstdio>
#include <nlohmann/json.hpp>
#include <ostream>
#include <string>

#include "host/timing.hpp"

namespace avaloha::app {

inline nlohmann::json stages_json(const host::LoopTiming& t) {
  nlohmann::json stages = nlohmann::json::object();
  for (int s = 0; s < host::kStageCount; ++s) {
    const host::Histogram& h = t.stages[s];
    if (!h.count()) continue;
    stages[std::string(host::stage_name(static_cast<host::Stage>(s)))] = {
        {"count", h.count()},
        {"p50_us", h.percentile(0.5) / 1e3},
        {"p99_us", h.percentile(0.99) / 1e3},
        {"max_us", h.max() / 1e3},
        {"mean_us", h.mean() / 1e3}};
  }
  return stages;
}

inline void print_stages(std::ostream& out, const host::LoopTiming& t) {
  out << "  stage           p50 us    p99 us    max us\n";
  for (int s = 0; s < host::kStageCount; ++s) {
    const host::Histogram& h = t.stages[s];
    if (!h.count()) continue;
    char line[96];
    std::snprintf(line, sizeof line, "  %-12s %9.1f %9.1f %9.1f\n",
                  std::string(host::stage_name(static_cast<host::Stage>(s))).c_str(),
                  h.percentile(0.5) / 1e3, h.percentile(0.99) / 1e3, h.max() / 1e3);
    out << line;
  }
}

}  // namespace avaloha::app
