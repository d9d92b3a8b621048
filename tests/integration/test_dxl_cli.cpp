// `avaloha dxl` as a user runs it, against firmware-sim.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "support/fwsim_fixture.hpp"
#include "support/run_cli.hpp"

namespace avaloha::testing {
namespace {

nlohmann::json json_of(const Run& r) {
  const auto start = r.out.find('{');
  return nlohmann::json::parse(r.out.substr(start == std::string::npos ? 0 : start));
}

TEST(DxlCli, ScanListsTheViperXLayout) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  const auto r =
      run_avaloha("dxl scan --port " + sim->pty("arm") + " --ids 0-12 --bauds 1000000 --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = json_of(r);
  ASSERT_EQ(j["servos"].size(), 9u);
  const std::uint16_t want[] = {1120, 1120, 1120, 1120, 1120, 1120, 1120, 1020, 1020};
  for (int i = 0; i < 9; ++i) {
    EXPECT_EQ(j["servos"][i]["id"], i + 1);
    EXPECT_EQ(j["servos"][i]["model"], want[i]);
  }
  EXPECT_EQ(j["servos"][2]["joint"], "shoulder_shadow");
  EXPECT_EQ(j["servos"][2]["secondary_id"], 2);
  EXPECT_EQ(j["servos"][1]["drive_mode"], 1);
  bool vx = false;
  for (const auto& l : j["layouts"])
    vx = vx || l["layout"] == "vx300s";
  EXPECT_TRUE(vx);
  const auto human =
      run_avaloha("dxl scan --port " + sim->pty("arm") + " --ids 1-9 --bauds 1000000");
  EXPECT_NE(human.out.find("XM540-W270"), std::string::npos);
  EXPECT_NE(human.out.find("matches vx300s"), std::string::npos);
}

TEST(DxlCli, ScanFindsAFactoryDefaultReplacement) {
  auto sim = start_fwsim({"--bus", "av=av7,factory=9"});
  ASSERT_TRUE(sim);
  const auto r = run_avaloha("dxl scan --port " + sim->pty("av") + " --ids 0-10 --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = json_of(r);
  EXPECT_EQ(j["servos"].size(), 9u);  // 8 at 1 Mbps, 1 at 57600
  bool factory = false;
  for (const auto& s : j["servos"]) {
    factory = factory || (s["id"] == 1 && s["baud"] == 57600 && s["return_delay"] == 250);
  }
  EXPECT_TRUE(factory);
  EXPECT_NE(r.out.find("factory settings"), std::string::npos);
}

TEST(DxlCli, ReadWriteByNameAndEepromGuard) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  const std::string port = " --port " + sim->pty("arm");
  auto r = run_avaloha("dxl read" + port + " --id 2 drive_mode max_position_limit --json");
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = json_of(r);
  EXPECT_EQ(j["drive_mode"]["raw"], 1);
  EXPECT_EQ(j["max_position_limit"]["raw"], 2867);
  ASSERT_EQ(run_avaloha("dxl write" + port + " --id 1 torque_enable 1").code, 0);
  r = run_avaloha("dxl write" + port + " --id 1 return_delay_time 5");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("torque_enable 0"), std::string::npos) << r.out;
  r = run_avaloha("dxl write" + port + " --id 1 goal_position 0.5 --si");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("-> 2374"), std::string::npos) << r.out;
  r = run_avaloha("dxl read" + port + " --id 1 no_such_thing");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("no register 'no_such_thing'"), std::string::npos);
}

TEST(DxlCli, AValueThatIsNotExactlyANumberIsRefusedAndNothingMoves) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  const std::string port = " --port " + sim->pty("arm");
  for (const char* bad : {"1e3", "1.9", "2048abc"}) {
    const auto r = run_avaloha("dxl write" + port + " --id 1 goal_position " + bad);
    EXPECT_EQ(r.code, 2) << bad << ": " << r.out;
    EXPECT_NE(r.out.find("not a whole number"), std::string::npos) << r.out;
  }
  const auto r = run_avaloha("dxl read" + port + " --id 1 goal_position --json");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(json_of(r)["goal_position"]["raw"], 2048);
  // A bare write of the ID would leave two servos on ID 8; it points to set-id instead.
  const auto id = run_avaloha("dxl write" + port + " --id 9 id 8");
  EXPECT_EQ(id.code, 2);
  EXPECT_NE(id.out.find("dxl set-id"), std::string::npos) << id.out;
  EXPECT_EQ(run_avaloha("dxl ping" + port + " --id 9").code, 0);
  // Other spellings of the same registers are the same registers.
  for (const char* cmd : {" --id 1 ID 8", " --id 1 Id 8", " --id 1 7 8", " --id 9 Baud_Rate 1",
                          " --id 9 baud-rate 1", " --id 9 0x08 1"}) {
    const auto refused = run_avaloha("dxl write" + port + cmd);
    EXPECT_EQ(refused.code, 2) << cmd << ": " << refused.out;
  }
  EXPECT_EQ(run_avaloha("dxl ping" + port + " --id 1").code, 0);
  EXPECT_EQ(run_avaloha("dxl ping" + port + " --id 9").code, 0);
}

TEST(DxlCli, SetIdRefusesATakenIdAndMovesToAFreeOne) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  const std::string port = " --port " + sim->pty("arm");
  auto r = run_avaloha("dxl set-id" + port + " --id 9 --new-id 8");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.out.find("already taken"), std::string::npos);
  r = run_avaloha("dxl set-id" + port + " --id 9 --new-id 12");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(run_avaloha("dxl ping" + port + " --id 12").code, 0);
  EXPECT_EQ(run_avaloha("dxl ping" + port + " --id 9 --margin-ms 5").code, 1);
}

TEST(DxlCli, SetBaudAndMonitor) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  const std::string port = " --port " + sim->pty("arm");
  EXPECT_EQ(run_avaloha("dxl set-baud" + port + " --id 8 --new-baud 4000000").code, 0);
  EXPECT_EQ(run_avaloha("dxl ping" + port + " --id 8 --baud 4000000").code, 0);
  const auto m = run_avaloha("dxl monitor" + port + " --ids 1-3 --rate 20 --duration 0.2 --json");
  ASSERT_EQ(m.code, 0) << m.out;
  const auto first = nlohmann::json::parse(m.out.substr(0, m.out.find('\n')));
  ASSERT_EQ(first["servos"].size(), 3u);
  EXPECT_EQ(first["servos"][0]["link"], "ok");
  EXPECT_EQ(first["servos"][0]["position"], 2048);
}

TEST(DxlCli, BadInputGivesClearErrors) {
  auto r = run_avaloha("dxl scan --port /dev/ttyDXL_nope");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("/dev/ttyDXL_nope: no such device"), std::string::npos) << r.out;
  r = run_avaloha("dxl scan --port /dev/null --ids 300");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("0 to 252"), std::string::npos) << r.out;
  r = run_avaloha("dxl scan --port /dev/null --bauds 12345");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("not a Dynamixel baud rate"), std::string::npos) << r.out;
  for (const char* bad :
       {"--margin-ms 1e300", "--margin-ms nan", "--latency-ms nan", "--latency-ms -1"}) {
    r = run_avaloha(std::string("dxl ping --port /dev/null --id 1 ") + bad);
    EXPECT_EQ(r.code, 2) << bad << ": " << r.out;
    EXPECT_NE(r.out.find(std::string(bad).substr(0, std::string(bad).find(' '))), std::string::npos)
        << r.out;
    EXPECT_NE(r.out.find("give milliseconds"), std::string::npos) << r.out;
  }
  r = run_avaloha("dxl monitor --port /dev/null --rate nan");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--rate"), std::string::npos) << r.out;
  r = run_avaloha("dxl frobnicate");
  EXPECT_NE(r.code, 0);
  r = run_avaloha("dxl ping --id 1");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("--port"), std::string::npos) << r.out;
}

// A host that dies (SIGKILL: no handler runs, nothing is written on the way out) leaves the arm
// stopped by its own servos: the Bus Watchdog armed at activation trips on the silence.
TEST(DxlRun, AKilledRunLeavesEveryServoStoppedByItsWatchdog) {
#ifdef AVALOHA_CLI_BUS_ONLY
  GTEST_SKIP() << "this build's avaloha has no run (bus-only); ArmOverPty covers the watchdog";
#endif
  auto sim = start_fwsim({"--bus", "puppet_left=vx300s"});
  ASSERT_TRUE(sim);
  namespace fs = std::filesystem;
  const auto dir = fs::temp_directory_path() / ("avaloha_kill_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const auto cfg = (dir / "run.json").string();
  std::ofstream(cfg)
      << nlohmann::json(
             {{"backend", "dxl"},
              {"ticks", 1000000},
              {"period_ms", 20},
              {"bus_margin_ms", 50},
              {"bus_watchdog_ms", 300},  // room for a busy machine's slow tick
              {"controller", {{"type", "hold"}}},
              {"arms",
               {{{"name", "left"}, {"port", sim->pty("puppet_left")}, {"bus", "puppet_left"}}}},
              {"out", (dir / "out").string()}})
             .dump();
  const pid_t pid = fork();
  if (pid == 0) {
    std::freopen("/dev/null", "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    execl(AVALOHA_CLI_EXE, AVALOHA_CLI_EXE, "run", "--config", cfg.c_str(), nullptr);
    _exit(127);
  }
  ASSERT_GT(pid, 0);
  auto servos = [&] {
    return nlohmann::json::parse(sim->command("status"))["status"][0]["servos"];
  };
  auto all = [&](auto pred) {
    // Each turn is one answered status request to firmware-sim; the bound is generous.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < deadline) {
      bool ok = true;
      for (const auto& s : servos())
        ok = ok && pred(s);
      if (ok) return true;
    }
    return false;
  };
  // Ticking: every servo armed (shadows too, through their master's ID).
  ASSERT_TRUE(all([](const nlohmann::json& s) { return s["bus_watchdog"] == 15; }))
      << servos().dump();
  ASSERT_EQ(::kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status));
  EXPECT_TRUE(all([](const nlohmann::json& s) {
    return s["bus_watchdog"] == -1 && s["torque"].get<bool>();
  })) << "every servo stopped by its watchdog, holding: "
      << servos().dump();
  fs::remove_all(dir);
}

// The dxl backend over the robot's five buses (firmware-sim's preset, replies held for their wire
// time) at 200 Hz: every arm gets a bus thread of its own, and the run ticks to its end.
TEST(DxlRun, FiveBusesRunAt200HzWithAThreadPerBus) {
#ifdef AVALOHA_CLI_BUS_ONLY
  GTEST_SKIP() << "this build's avaloha has no run (bus-only)";
#endif
  auto sim = start_fwsim({"--preset", "avaloha", "--wire-timing"});
  ASSERT_TRUE(sim);
  namespace fs = std::filesystem;
  const auto dir = fs::temp_directory_path() / ("avaloha_200hz_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  nlohmann::json arms = nlohmann::json::array();
  for (const auto& [name, bus] :
       {std::pair{"left", "puppet_left"}, std::pair{"right", "puppet_right"},
        std::pair{"middle", "puppet_middle"}, std::pair{"leader_left", "master_left"},
        std::pair{"leader_right", "master_right"}})
    arms.push_back({{"name", name},
                    {"port", sim->pty(bus)},
                    {"bus", bus},
                    {"commanded", std::string(name).rfind("leader", 0) != 0}});
  const auto cfg = (dir / "run.json").string();
  std::ofstream(cfg) << nlohmann::json({{"backend", "dxl"},
                                        {"ticks", 200},
                                        {"period_ms", 5},
                                        {"max_stale_ticks", 1000},  // a busy machine's hiccups
                                        {"controller", {{"type", "hold"}}},
                                        {"arms", arms},
                                        {"out", (dir / "out").string()}})
                            .dump();
  const auto r = run_avaloha("run --json --config " + cfg);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto report = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(report["ticks"], 200);
  EXPECT_EQ(report["period_ms"], 5.0);
  EXPECT_EQ(report["bus_workers"], 5);
  EXPECT_EQ(report["stop"], "ticks done");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace avaloha::testing
