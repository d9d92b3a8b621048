// `avaloha demo`: the main job (sim_demo.cpp). `avaloha demo --bus`: firmware-sim's three
// follower buses scanned, then the followers driven by a slow wave through the real bus driver
// in a session on real deadlines, with the latency of every exchange against its wire time.
#include <iomanip>
#include <iostream>

#include "app/session.hpp"
#include "common.hpp"
#include "hal/dxl_bus.hpp"
#include "hal/servo_maintenance.hpp"
#include "protocol/control_table.hpp"
#include "run_command.hpp"
#include "sim_demo.hpp"

namespace avaloha::cli {
namespace {

using json = nlohmann::json;

struct DemoOptions {
  bool bus = false;
  double seconds = 4.0;
  double rate = 50.0;
  std::string out = "out/demo";
  bool json = false;
};

// What answers on each bus, as `avaloha dxl scan` would say it.
json scan(const app::FirmwareSimProcess& fwsim, bool quiet) {
  json buses = json::array();
  for (const auto& [name, pty] : fwsim.ptys()) {
    hal::BusConfig cfg;
    cfg.path = pty;
    cfg.timing.margin = std::chrono::milliseconds(20);
    auto bus = hal::DxlBus::open(cfg);
    if (!bus) throw UsageError("demo --bus: " + bus.error().message);
    json jb = {{"bus", name}, {"pty", pty}, {"servos", json::array()}};
    const std::vector<std::uint8_t> ids = {1, 2, 3, 4, 5, 6, 7, 8, 9};
    const std::vector<std::uint32_t> bauds = {bus->baud()};
    const auto found = hal::maintenance::scan(*bus, ids, bauds);
    if (!found) throw UsageError("demo --bus: " + name + ": " + found.error().message);
    for (const auto& f : found->servos)
      jb["servos"].push_back({{"id", f.id}, {"model", hal::maintenance::model_name(f.model)}});
    if (!quiet)
      std::cout << "  scan " << std::left << std::setw(14) << name << jb["servos"].size()
                << " servos on " << pty << "\n";
    buses.push_back(jb);
  }
  return buses;
}

int run_bus_demo(const DemoOptions& d) {
  app::RunConfig c;
  c.backend = app::BackendKind::kHil;
  c.firmware_sim.physics = false;  // the servos alone, moving in real time
  c.period_ms = 1000.0 / d.rate;
  c.ticks = std::max<std::int64_t>(2, std::llround(d.seconds * d.rate));
  c.controller.type = app::ControllerType::kWave;
  c.out = d.out;
  const auto hooks = make_bench_hooks(d.out, d.json);
  app::Session session(c, "demo --bus", hooks.get());
  if (!d.json)
    std::cout << "firmware-sim is playing the three AV-ALOHA follower buses on pseudo-terminals\n";
  const json buses = scan(*session.backend().fwsim, d.json);
  if (!d.json)
    std::cout << "driving the three follower arms for " << d.seconds << " s at " << d.rate
              << " Hz (a session: the host loop on CLOCK_MONOTONIC, one sync write + one fast "
                 "sync read per arm per tick)...\n";
  std::optional<StopOnSignal> stop_on_signal(std::in_place);
  app::RunReport r = session.run(&stop_on_signal->flag());
  stop_on_signal.reset();
  r.json["buses"] = buses;
  std::ofstream(std::filesystem::path(d.out) / "demo.json") << r.json.dump(2) << "\n";
  if (d.json)
    print_json(r.json);
  else
    std::cout << "The round trip runs over pseudo-terminals, so it is the host and kernel cost, "
                 "not the wire:\nfirmware-sim answers at once unless started with --wire-timing "
                 "(avaloha bench --config tools/configs/bench_hil.json).\n";
  return finish_run(r);
}

}  // namespace

void register_demo(CLI::App& app) {
  auto* demo = app.add_subcommand("demo", summary("demo"));
  auto d = std::make_shared<DemoOptions>();
  demo->add_flag("--bus", d->bus, "the bus demo: scan firmware-sim's buses, drive the followers");
  demo->add_option("--seconds", d->seconds, "--bus: how long to drive the arms")
      ->capture_default_str()
      ->check(CLI::Range(0.1, 3600.0));
  demo->add_option("--rate", d->rate, "--bus: control rate in Hz")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 1000.0));
  demo->add_option("--out", d->out, "output folder")->capture_default_str();
  demo->add_flag("--json", d->json, "also print the report as JSON");
  auto s = std::make_shared<SimDemoOptions>();
  demo->add_option("--task", s->task, "task of the scripted demonstration")->capture_default_str();
  demo->add_option("--seed", s->seed, "seed of its randomised start")->capture_default_str();
  demo->add_option("--width", s->width, "camera width")->check(CLI::Range(16, 1280));
  demo->add_option("--height", s->height, "camera height")->check(CLI::Range(16, 960));
  demo->callback([d, s] {
    if (d->bus) run_subcommand("demo", [&] { return run_bus_demo(*d); });
    s->out = d->out;
    s->json = d->json;
    run_subcommand("demo", [&] { return run_sim_demo(*s); });
  });
}

}  // namespace avaloha::cli
