// The HIL path's cost per tick over the in-process path: the same hold loop on the same task and
// seed, once on sim::SimRobot (physics in-process) and once on three hal::DxlArm over firmware-sim
// --physics (real bus driver, ptys, the world stepping in the other process), interleaved over
// rounds (in-process, HIL, in-process, HIL, ...). Prints per-tick cost (medians over the rounds,
// with the spread of the round means), the ratio HIL / in-process, and each against the 40 ms
// control period (real time).
//
//   bench_hil [TICKS per run, 500] [ROUNDS, 5]
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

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

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// The field `f` of every round: median, lowest, highest.
struct Summary {
  double median, lo, hi;
};
Summary summary(const std::vector<Figures>& rounds, double Figures::*f) {
  std::vector<double> v;
  for (const auto& r : rounds)
    v.push_back(r.*f);
  return {median(v), *std::min_element(v.begin(), v.end()), *std::max_element(v.begin(), v.end())};
}

}  // namespace

int main(int argc, char** argv) {
  const int ticks = argc > 1 ? std::max(10, std::atoi(argv[1])) : 500;
  const int rounds = argc > 2 ? std::max(1, std::atoi(argv[2])) : 5;
  host::LoopConfig lc;
  lc.max_ticks = ticks;
  auto fw = app::FirmwareSimProcess::start(
      AVALOHA_FWSIM_EXE,
      {"--bus", "puppet_left=vx300s", "--bus", "puppet_right=vx300s", "--bus", "puppet_middle=av7",
       "--physics", "peg_insertion", "--physics-seed", "1"});
  if (!fw) {
    std::fprintf(stderr, "%s\n", fw.error().c_str());
    return 1;
  }
  std::vector<Figures> in_rounds, hil_rounds;
  for (int r = 0; r < rounds; ++r) {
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
    in_rounds.push_back(figures(in_process));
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
    hil_rounds.push_back(figures(hil));
    std::fprintf(stderr, "round %d/%d: in-process mean %.1f us, HIL mean %.1f us\n", r + 1, rounds,
                 in_rounds.back().mean_us, hil_rounds.back().mean_us);
  }
  const double period_us = lc.period_ns / 1e3;
  std::printf(
      "%d rounds of %d ticks each side, interleaved; hold, peg_insertion seed 1, no "
      "cameras; per tick (start to start), us, median over the rounds\n",
      rounds, ticks);
  std::printf("%-12s %9s %9s %9s %22s %10s %10s %12s\n", "path", "p50", "p99", "max",
              "mean [round spread]", "read", "write", "x real time");
  for (const auto& [name, f] :
       {std::pair{"in-process", &in_rounds}, std::pair{"HIL (ptys)", &hil_rounds}}) {
    const auto mean = summary(*f, &Figures::mean_us);
    char spread[48];
    std::snprintf(spread, sizeof spread, "%.1f [%.1f-%.1f]", mean.median, mean.lo, mean.hi);
    std::printf("%-12s %9.1f %9.1f %9.1f %22s %10.1f %10.1f %12.1f\n", name,
                summary(*f, &Figures::p50_us).median, summary(*f, &Figures::p99_us).median,
                summary(*f, &Figures::max_us).median, spread, summary(*f, &Figures::read_us).median,
                summary(*f, &Figures::write_us).median, period_us / mean.median);
  }
  const double a = summary(in_rounds, &Figures::mean_us).median,
               b = summary(hil_rounds, &Figures::mean_us).median;
  std::printf(
      "HIL / in-process: %.2f (medians of the round means); HIL over in-process: +%.1f us "
      "a tick\n",
      b / a, b - a);
  return 0;
}
