// How `avaloha bench` rides on `avaloha run`: probes wrapped around the backend's arms and cameras,
// an extra tick sink, and a section added to the run report.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hal/dxl_arm.hpp"
#include "hal/robot.hpp"
#include "host/loop.hpp"

namespace avaloha::sim {
class SimRobot;
}

namespace avaloha::cli {

struct RunProbeContext {
  std::string backend;  // sim, hil, dxl
  std::vector<hal::Arm*>& arms;
  std::vector<hal::Camera*>& cameras;
  std::vector<hal::DxlArm*> dxl;  // parallel to arms on the hil and dxl backends
  const hal::Clock& loop_clock;
  const sim::SimRobot* sim;  // the in-process backend only
  double period_s;
};

class RunHooks {
 public:
  virtual ~RunHooks() = default;
  // May replace arms and cameras with decorators (they must outlive the run).
  virtual void wrap(RunProbeContext& ctx) = 0;
  virtual host::TickSink* sink() = 0;
  virtual void report(const host::Loop& loop, const std::string& controller,
                      nlohmann::json& report) = 0;
  // false: the hooks print their own summary instead of the run's.
  virtual bool print_run_summary() const { return true; }
};

// Reads a run config file; throws UsageError naming the file.
nlohmann::json load_run_config(const std::string& path);
// `avaloha run` on a parsed config; `where` names it in errors.
int run_config(const nlohmann::json& cfg, const std::string& where, bool as_json, RunHooks* hooks);

}  // namespace avaloha::cli
