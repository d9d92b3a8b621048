// `avaloha bench` as a user runs it: on the in-process simulation and over firmware-sim (HIL with
// wire timing), the table's rows, references and ratios, the JSON and the plot; bad flags.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

json row(const json& report, const std::string& stage) {
  for (const auto& r : report["bench"]["rows"])
    if (r["stage"] == stage) return r;
  ADD_FAILURE() << "no row '" << stage << "' in " << report["bench"].dump(1);
  return json::object();
}

void expect_ordered(const json& r) {
  EXPECT_LE(r["p50_us"].get<double>(), r["p99_us"].get<double>()) << r.dump();
  EXPECT_LE(r["p99_us"].get<double>(), r["max_us"].get<double>()) << r.dump();
  EXPECT_GT(r["count"].get<int>(), 0) << r.dump();
}

TEST(BenchCli, SimulationRowsCoverIkCamerasRenderPhysicsAndRecord) {
  const auto dir = scratch("sim");
  const auto cfg = dir / "bench.json.in";
  std::ofstream(cfg) << R"({"backend": "sim", "task": "peg_insertion", "seed": 2,
    "controller": {"type": "look_at", "arm": "middle", "points": [[0.0, 0.1, 0.05]],
                   "ticks_per_point": 30, "distance": 0.35},
    "cameras": {"render": true, "width": 64, "height": 48},
    "record": {"episode": "ignored/episode_{n}.hdf5"}})";
  const auto r = run_avaloha("bench --config " + cfg.string() + " --duration-s 1 --out " +
                             (dir / "out").string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("render (sim)"), std::string::npos) << r.out;
  json report;
  std::ifstream(dir / "out" / "bench.json") >> report;
  EXPECT_EQ(report["ticks"], 25);
  for (const char* stage : {"ik", "decide (look_at)", "render (sim)", "physics (sim)",
                            "record hand-off", "tick work", "frame age zed_cam_left"}) {
    const auto x = row(report, stage);
    expect_ordered(x);
    EXPECT_DOUBLE_EQ(x["reference_us"].get<double>(), 40000.0) << stage;
  }
  // Lockstep: the frame is rendered for the tick that reads it.
  EXPECT_EQ(row(report, "frame age zed_cam_left")["max_us"].get<double>(), 0.0);
  EXPECT_TRUE(fs::exists(dir / "out" / "bench.png"));
  EXPECT_TRUE(fs::exists(dir / "out" / "episode_0.hdf5")) << "the episode goes into --out";
}

TEST(BenchCli, HilBusRoundTripsAreNeverFasterThanTheirWireTime) {
  const auto dir = scratch("hil");
  const auto cfg = dir / "bench_hil.json";
  std::ofstream(cfg) << R"({"backend": "hil", "task": "peg_insertion", "seed": 1,
    "period_ms": 20, "controller": {"type": "hold"}, "firmware_sim": {"wire_timing": true}})";
  const auto r = run_avaloha("bench --config " + cfg.string() + " --duration-s 1 --rate-hz 50 " +
                             "--json --out " + (dir / "out").string());
  ASSERT_EQ(r.code, 0) << r.out;
  json report;
  std::ifstream(dir / "out" / "bench.json") >> report;
  EXPECT_EQ(report["ticks"], 50);
  // Fast sync read of 7 servos x 10 bytes: 21 request + 106 reply bytes, 10 bits each at 1 Mbps.
  for (const char* arm : {"left", "right", "middle"}) {
    const auto read = row(report, std::string("bus read ") + arm);
    expect_ordered(read);
    EXPECT_NEAR(read["reference_us"].get<double>(), 1270.0, 0.5) << read.dump();
    EXPECT_GE(read["p50_us"].get<double>(), read["reference_us"].get<double>()) << read.dump();
    EXPECT_GT(row(report, std::string("bus write ") + arm)["reference_us"].get<double>(), 0.0);
  }
  EXPECT_DOUBLE_EQ(row(report, "interval")["reference_us"].get<double>(), 20000.0);
}

TEST(BenchCli, BadFlagsAreNamed) {
  auto r = run_avaloha("bench --config tools/configs/does_not_exist.json");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("does_not_exist.json"), std::string::npos) << r.out;
  const auto dir = scratch("bad");
  std::ofstream(dir / "sim.json") << R"({"backend": "sim"})";
  r = run_avaloha("bench --config " + (dir / "sim.json").string() + " --rate-hz 50");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--rate-hz"), std::string::npos) << r.out;
  r = run_avaloha("bench --config " + (dir / "sim.json").string() + " --duration-s 0");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--duration-s"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace avaloha::testing
