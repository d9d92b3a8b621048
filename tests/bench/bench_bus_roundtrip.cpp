// A full-arm tick over a pseudo-terminal against firmware-sim: one sync write of goal positions
// and one (fast) sync read of current+velocity+position, for 9 and 21 servos, next to the wire
// time of the same exchange at 1 Mbps and 4 Mbps.
#include <benchmark/benchmark.h>

#include <map>
#include <memory>

#include "app/fwsim_process.hpp"
#include "hal/dxl_bus.hpp"
#include "protocol/control_table.hpp"
#include "ratio_reporter.hpp"

namespace {

namespace p = avaloha::protocol;
using avaloha::hal::DxlBus;

// One firmware-sim per configuration, kept for the whole run.
struct Rig {
  std::unique_ptr<avaloha::app::FirmwareSimProcess> sim;
  std::unique_ptr<DxlBus> bus;
};

Rig* rig(int servos, bool wire_timing) {
  static std::map<std::pair<int, bool>, Rig> rigs;
  auto& r = rigs[{servos, wire_timing}];
  if (r.bus) return &r;
  std::vector<std::string> args = {"--bus", servos == 9 ? "arm=vx300s" : "arm=three_arms"};
  if (wire_timing) args.emplace_back("--wire-timing");
  auto sim = avaloha::app::FirmwareSimProcess::start(AVALOHA_FWSIM_EXE, args);
  if (!sim) return nullptr;
  r.sim = std::make_unique<avaloha::app::FirmwareSimProcess>(std::move(sim.value()));
  avaloha::hal::BusConfig cfg;
  cfg.path = r.sim->pty("arm");
  cfg.timing.margin = std::chrono::milliseconds(20);
  auto bus = DxlBus::open(cfg);
  if (!bus) return nullptr;
  r.bus = std::make_unique<DxlBus>(std::move(bus.value()));
  return &r;
}

void BM_SyncRoundTrip(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const bool fast = state.range(1) != 0;
  const bool wire_timing = state.range(2) != 0;
  Rig* r = rig(n, wire_timing);
  if (r == nullptr) {
    state.SkipWithError("firmware-sim did not start");
    return;
  }
  std::vector<std::uint8_t> ids;
  for (int i = 1; i <= n; ++i)
    ids.push_back(static_cast<std::uint8_t>(i));
  avaloha::hal::WriteGroup goals(ids, p::reg::kGoalPosition, 4);
  avaloha::hal::ReadGroup state_read(ids, p::reg::kPresentCurrent, 10, fast);
  std::size_t failures = 0;
  std::uint32_t k = 0;
  for (auto _ : state) {
    goals.set(0, static_cast<std::int32_t>(2048 + (k++ % 100)));
    if (!r->bus->transact(goals, state_read).all_ok()) ++failures;
  }
  const std::size_t bytes =
      goals.request_bytes() + state_read.request_bytes() + state_read.reply_bytes();
  state.counters["bytes"] = static_cast<double>(bytes);
  state.counters["failures"] = static_cast<double>(failures);
  state.counters["ref_wire_1M_ns"] =
      static_cast<double>(avaloha::hal::wire_time(bytes, 1000000).count());
  state.counters["ref_wire_4M_ns"] =
      static_cast<double>(avaloha::hal::wire_time(bytes, 4000000).count());
  state.SetLabel(std::string(fast ? "fast sync read" : "sync read") +
                 (wire_timing ? ", firmware-sim paces the wire at 1 Mbps" : ""));
}

}  // namespace

// Args: servos, fast sync read, firmware-sim wire timing.
BENCHMARK(BM_SyncRoundTrip)
    ->Args({9, 0, 0})
    ->Args({9, 1, 0})
    ->Args({21, 0, 0})
    ->Args({21, 1, 0})
    ->Args({9, 0, 1})
    ->Args({21, 1, 1})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime()
    ->MinTime(1.0);

AVALOHA_BENCHMARK_MAIN()
