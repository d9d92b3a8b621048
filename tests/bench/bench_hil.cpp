// The HIL path's cost per tick over the in-process path: the same hold loop on the same task and
// seed, once on sim::SimRobot (physics in-process) and once on three hal::DxlArm over firmware-sim
// --physics (real bus driver, ptys, the world stepping in the other process). Prints per-tick
// cost, the ratio HIL / in-process, and each against the 40 ms control period (real time).
#include <cstdio>
#include <cstdlib>
#include <memory>

#include "app/fwsim_process.hpp"
#include "hal/dxl_arm.hpp"
#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "sim/robot.hpp"

namespace {

using namespace avaloha;

struct Figures {
  double p50_us, p99_us, max_us, mean_us, read_us, write_us;
};

Figures figures(const host::Loop& loop) {
  const auto& t = loop.timing();
  const auto& i = t[host::Stage::kInterval];
  return {i.percentile(0.5) / 1e3,
          i.percentile(0.99) / 1e3,
          i.max() / 1e3,
          i.mean() / 1e3,
          t[host::Stage::kRead].mean() / 1e3,
          t[host::Stage::kWrite].mean() / 1e3};
}

}  // namespace

int main(int argc, char** argv) {
  const int ticks = argc > 1 ? std::atoi(argv[1]) : 500;
  host::LoopConfig lc;
  lc.max_ticks = ticks;

  sim::SimRobotOptions so;
  so.render = false;
  so.seed = 1;
  sim::SimRobot robot(so);
  lc.period_ns = static_cast<std::int64_t>(robot.control_period() * 1e9);
  host::HoldController hold_a;
  host::Loop in_process(lc, robot.arms(), {}, robot.clock(), hold_a);
  if (in_process.run() != host::StopReason::kTicksDone) {
    std::fprintf(stderr, "in-process run failed: %s\n", in_process.why().c_str());
    return 1;
  }

  auto fw = app::FirmwareSimProcess::start(
      AVALOHA_FWSIM_EXE,
      {"--bus", "puppet_left=vx300s", "--bus", "puppet_right=vx300s", "--bus", "puppet_middle=av7",
       "--physics", "peg_insertion", "--physics-seed", "1"});
  if (!fw) {
    std::fprintf(stderr, "%s\n", fw.error().c_str());
    return 1;
  }
  std::vector<std::unique_ptr<hal::DxlArm>> arms;
  std::vector<hal::Arm*> ptrs;
  for (const char* bus : {"puppet_left", "puppet_right", "puppet_middle"}) {
    hal::DxlArmConfig c;
    c.name = bus;
    c.bus.path = fw.value().pty(bus);
    c.bus.timing.margin = std::chrono::milliseconds(200);
    c.calibration = *hal::default_calibration(bus);
    arms.push_back(std::make_unique<hal::DxlArm>(c));
    ptrs.push_back(arms.back().get());
  }
  hal::SteppedClock clock;
  host::HoldController hold_b;
  host::Loop hil(lc, ptrs, {}, clock, hold_b);
  if (hil.run() != host::StopReason::kTicksDone) {
    std::fprintf(stderr, "HIL run failed: %s\n", hil.why().c_str());
    return 1;
  }
  const Figures a = figures(in_process), b = figures(hil);
  const double period_us = lc.period_ns / 1e3;
  std::printf("%d ticks, hold, peg_insertion seed 1, no cameras; per tick (start to start), us\n",
              ticks);
  std::printf("%-12s %9s %9s %9s %9s %10s %10s %12s\n", "path", "p50", "p99", "max", "mean", "read",
              "write", "x real time");
  for (const auto& [name, f] : {std::pair{"in-process", a}, std::pair{"HIL (ptys)", b}})
    std::printf("%-12s %9.1f %9.1f %9.1f %9.1f %10.1f %10.1f %12.1f\n", name, f.p50_us, f.p99_us,
                f.max_us, f.mean_us, f.read_us, f.write_us, period_us / f.mean_us);
  std::printf("HIL / in-process: %.2f (mean), %.2f (p50); HIL over in-process: +%.1f us a tick\n",
              b.mean_us / a.mean_us, b.p50_us / a.p50_us, b.mean_us - a.mean_us);
  return 0;
}
