// The guided bring-up as a library: its options checked, the steps run in order, the outcome.
#include <algorithm>
#include <sstream>

#include "bringup_parts.hpp"

namespace avaloha::app {

using namespace bringup_detail;

BringupResult run_bringup(const BringupOptions& o, Operator& op) {
  const auto* layout = p::find_layout(o.layout);
  if (!layout || o.layout == "three_arms")
    throw ConfigError("--layout '" + o.layout + "': use av7, vx300s or wx250s");
  if (!(o.sweep_speed_deg_s > 0 && o.sweep_speed_deg_s <= 90))
    throw ConfigError("--sweep-speed-deg-s must be in (0, 90]");
  if (!(o.spike_ma > 0) || !(o.sweep_rate_hz >= 5 && o.sweep_rate_hz <= 200) ||
      !(o.margin_deg >= 0) || !(o.sweep_range_deg > 0))
    throw ConfigError(
        "--spike-ma and --sweep-range-deg must be > 0, --sweep-rate-hz 5..200, --margin-deg >= 0");
  const std::vector<std::string> steps = bringup_steps(o.steps);
  Bringup b(o, *layout, op);
  BringupResult result;
  int& rc = result.exit_code;
  std::string& why = result.why;
  for (const auto& s : steps) {
    try {
      b.run_step(s);
    } catch (const NotApproved& e) {
      why = e.what();
      rc = 3;
    } catch (const StepFailed& e) {
      why = e.what();
      rc = 1;
    }
    if (rc != 0) {
      b.note_failure(why);
      result.stopped_at = s;
      break;
    }
  }
  result.summary = b.summary();
  return result;
}

std::vector<std::string> bringup_steps(const std::string& spec) {
  std::vector<std::string> steps;
  if (spec == "all") {
    steps.assign(std::begin(kStepNames), std::end(kStepNames));
    return steps;
  }
  std::stringstream in(spec);
  for (std::string s; std::getline(in, s, ',');) {
    if (std::find(std::begin(kStepNames), std::end(kStepNames), s) == std::end(kStepNames))
      throw ConfigError("--steps: unknown step '" + s +
                        "'; steps: discover, configure, zero, directions, sweep, camera, write "
                        "(or all)");
    steps.push_back(s);
  }
  return steps;
}

}  // namespace avaloha::app
