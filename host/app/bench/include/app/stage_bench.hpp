// The bench: the latency of every stage a tick passes through on a session's backend (each
// arm's bus read and write next to the wire time of the same exchange, the IK, the controller,
// each camera's frame age, render and physics in simulation, the recorder's hand-off, tick work,
// interval and jitter), as session hooks that add a p50 / p99 / max table and a histogram plot to
// the run report. Any front end (bench, demo --bus, the teleop benchmark) uses the same hooks.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "app/run_config.hpp"
#include "app/session.hpp"

namespace avaloha::app {

// Hooks that time the session; report() adds report["bench"] = {rows, plot} and writes
// OUT/bench.json and OUT/bench.png. Each row: stage, count, p50_us, p99_us, max_us, mean_us,
// reference, reference_us, p99_over_reference.
std::unique_ptr<SessionHooks> make_stage_bench(const std::string& out_dir);

// "12.3 us" below a millisecond, "4.56 ms" above: how the bench writes a duration.
std::string format_duration_ns(double ns);

// The run config of a bench: `config` (a run config's JSON) for `duration_s` at `rate_hz` (0:
// the config's period; the sim backend only runs at its model's 25 Hz), a hold controller unless
// it names one, writing under `out` (empty: the config's `out`, else out/bench). ConfigError on
// bad input, naming the flag.
RunConfig bench_run_config(nlohmann::json config, const std::string& where, double duration_s,
                           double rate_hz, std::string out);

}  // namespace avaloha::app
