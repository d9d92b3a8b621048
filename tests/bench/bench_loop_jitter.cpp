// Tick jitter of the host loop on the monotonic clock (stock kernel, no SCHED_FIFO): 50, 200 and
// 500 Hz (optionally with SCHED_FIFO: `bench_loop_jitter SECONDS fifo`) with three 7-joint arms
// that answer at once, so what is measured is the loop and the kernel's wake-up, not a bus. Prints
// p50 / p99 / max next to the period as ratios.
#include <cstdio>
#include <cstdlib>

#include <string>
#include "host/controllers.hpp"
#include "host/loop.hpp"
#include "host/realtime.hpp"

namespace {

using namespace avaloha;

class NullArm final : public hal::Arm {
 public:
  std::string_view name() const noexcept override { return "null"; }
  int joint_count() const noexcept override { return 7; }
  std::string_view joint_name(int) const noexcept override { return "j"; }
  void limits(int, double& lo, double& hi) const noexcept override {
    lo = -3;
    hi = 3;
  }
  bool configure() override { return true; }
  bool activate() override { return true; }
  bool deactivate() override { return true; }
  hal::ArmState state() const noexcept override { return hal::ArmState::kActive; }
  std::string_view why() const noexcept override { return ""; }
  hal::IoStatus read(hal::JointState& out) noexcept override {
    out.count = 7;
    return hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double>) noexcept override { return hal::IoStatus::kOk; }
};

}  // namespace

int main(int argc, char** argv) {
  const double seconds = argc > 1 ? std::atof(argv[1]) : 3.0;
  // "fifo": SCHED_FIFO 80 + mlockall on the loop's thread (ignore mode: says what was refused).
  if (argc > 2 && std::string(argv[2]) == "fifo") {
    host::RealtimeConfig rt;
    rt.mode = host::RealtimeMode::kIgnore;
    rt.fifo_priority = 80;
    rt.lock_memory = true;
    const auto r = host::apply_realtime(rt);
    for (const auto& g : r.granted)
      std::printf("granted: %s\n", g.c_str());
    for (const auto& g : r.refused)
      std::printf("refused: %s\n", g.c_str());
  }
  NullArm a, b, c;
  hal::Arm* arms[] = {&a, &b, &c};
  hal::MonotonicClock clock;
  std::printf("%-8s %8s %10s %10s %10s %10s %10s %8s %8s\n", "rate", "ticks", "period us",
              "jitter p50", "p99", "max", "max/period", "overruns", "skipped");
  for (int hz : {50, 200, 500}) {
    host::HoldController hold;
    host::LoopConfig lc;
    lc.period_ns = 1'000'000'000 / hz;
    lc.max_ticks = static_cast<std::int64_t>(seconds * hz);
    host::Loop loop(lc, arms, {}, clock, hold);
    loop.run();
    const auto& j = loop.timing()[host::Stage::kJitter];
    std::printf("%-8s %8lld %10.0f %10.1f %10.1f %10.1f %10.4f %8lld %8lld\n",
                (std::to_string(hz) + " Hz").c_str(), static_cast<long long>(loop.ticks()),
                lc.period_ns / 1e3, j.percentile(0.5) / 1e3, j.percentile(0.99) / 1e3,
                j.max() / 1e3, static_cast<double>(j.max()) / lc.period_ns,
                static_cast<long long>(loop.timing().overruns),
                static_cast<long long>(loop.timing().skipped_ticks));
  }
  std::printf(
      "(jitter = |tick interval - period|; max/period is the ratio to the reference, the "
      "period)\n");
  return 0;
}
