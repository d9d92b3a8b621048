// `avaloha demo`: the main job (sim_demo.cpp), and `avaloha demo --bus`: starts firmware-sim
// with the five AV-ALOHA buses, scans them, then drives the three follower arms at 50 Hz through
// the real bus driver and reports what the bus did and how long each exchange took against its
// wire time.
#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <thread>

#include "app/fwsim_process.hpp"
#include "common.hpp"
#include "protocol/arm_layout.hpp"
#ifdef AVALOHA_WITH_SIM_DEMO
#include "sim_demo.hpp"
#endif

namespace avaloha::cli {
namespace {

namespace p = avaloha::protocol;
namespace fs = std::filesystem;
using json = nlohmann::json;

struct DemoOptions {
  bool bus = false;
  double seconds = 4.0;
  double rate = 50.0;
  std::string out = "out/demo";
  bool json = false;
};

struct Arm {
  std::string bus;
  const p::ArmLayout* layout;
  std::unique_ptr<hal::DxlBus> dxl;
  std::unique_ptr<hal::WriteGroup> goals;
  std::unique_ptr<hal::ReadGroup> state;
  std::vector<std::uint8_t> commanded;
  std::array<std::int32_t, 256> goal_of{};  // last goal per ID (shadows: their master's)
  std::vector<double> round_trip_ms;
  // Per tick, for the plot: goal, position, current of each commanded joint.
  std::vector<std::vector<std::array<double, 3>>> samples;
  std::size_t failures = 0;
};

// One panel per follower arm and joint: goal (dashed) and measured position (solid) in radians,
// current in mA on the panel's right scale.
void write_plot(const fs::path& path, const std::vector<Arm>& arms, double rate) {
  const int cols = 7, pw = 240, ph = 150, pad = 34;
  const int rows = static_cast<int>(arms.size());
  std::ofstream svg(path);
  svg << "<svg xmlns='http://www.w3.org/2000/svg' width='" << cols * pw + pad << "' height='"
      << rows * ph + pad << "' font-family='sans-serif' font-size='10'>\n"
      << "<rect width='100%' height='100%' fill='white'/>\n"
      << "<text x='6' y='14' font-size='12'>firmware-sim followers at " << rate
      << " Hz: goal (dashed), position (blue, rad), current (red, mA)</text>\n";
  for (int r = 0; r < rows; ++r) {
    const auto& a = arms[static_cast<std::size_t>(r)];
    for (int c = 0; c < cols && c < static_cast<int>(a.samples.size()); ++c) {
      const auto& sm = a.samples[static_cast<std::size_t>(c)];
      if (sm.empty()) continue;
      const int x0 = pad / 2 + c * pw, y0 = pad + r * ph;
      double lo = 1e9, hi = -1e9, imax = 1.0;
      for (const auto& v : sm) {
        lo = std::min({lo, v[0], v[1]});
        hi = std::max({hi, v[0], v[1]});
        imax = std::max(imax, std::abs(v[2]));
      }
      if (hi - lo < 1) hi = lo + 1;
      auto px = [&](std::size_t k) {
        return x0 + 4 +
               (pw - 12) * static_cast<double>(k) / std::max<std::size_t>(1, sm.size() - 1);
      };
      auto py = [&](double t) { return y0 + 16 + (ph - 30) * (1 - (t - lo) / (hi - lo)); };
      auto pi = [&](double ma) { return y0 + 16 + (ph - 30) * (0.5 - ma / (2 * imax)); };
      svg << "<rect x='" << x0 << "' y='" << y0 << "' width='" << pw - 4 << "' height='" << ph - 6
          << "' fill='none' stroke='#ccc'/>\n<text x='" << x0 + 4 << "' y='" << y0 + 11 << "'>"
          << a.bus << " "
          << p::find_slot(*a.layout, a.commanded[static_cast<std::size_t>(c)])->joint
          << "</text>\n<text x='" << x0 + 4 << "' y='" << y0 + ph - 10 << "' fill='#666'>"
          << std::fixed << std::setprecision(2) << p::position_to_rad(static_cast<std::int32_t>(lo))
          << " .. " << p::position_to_rad(static_cast<std::int32_t>(hi)) << " rad, +-"
          << std::setprecision(0) << imax << " mA</text>\n";
      std::cout.unsetf(std::ios::fixed);
      const char* style[3] = {"stroke='#444' stroke-dasharray='4 3'", "stroke='#1f5fbf'",
                              "stroke='#c0392b'"};
      for (int s = 0; s < 3; ++s) {
        svg << "<polyline fill='none' stroke-width='1.2' " << style[s] << " points='";
        for (std::size_t k = 0; k < sm.size(); ++k) {
          svg << px(k) << "," << (s == 2 ? pi(sm[k][2]) : py(sm[k][static_cast<std::size_t>(s)]))
              << " ";
        }
        svg << "'/>\n";
      }
    }
  }
  svg << "</svg>\n";
}

int run_demo(const DemoOptions& d) {
  auto sim = app::FirmwareSimProcess::start(app::FirmwareSimProcess::default_executable(),
                                            {"--preset", "avaloha"});
  if (!sim) {
    std::cerr << "avaloha demo: " << sim.error() << "\n";
    return 2;
  }
  fs::create_directories(d.out);
  std::cout << "firmware-sim is playing the five AV-ALOHA buses on pseudo-terminals:\n";
  for (const auto& [name, pty] : sim->ptys())
    std::cout << "  " << std::left << std::setw(14) << name << pty << "\n";

  // 1. Scan every bus as `avaloha dxl scan` would.
  json report;
  report["buses"] = json::array();
  std::vector<Arm> arms;
  for (const auto& [name, pty] : sim->ptys()) {
    hal::BusConfig cfg;
    cfg.path = pty;
    cfg.timing.margin = std::chrono::milliseconds(20);
    auto bus = hal::DxlBus::open(cfg);
    if (!bus) {
      std::cerr << "avaloha demo: " << bus.error().message << "\n";
      return 2;
    }
    json jb = {{"bus", name}, {"pty", pty}, {"servos", json::array()}};
    for (std::uint8_t id = 1; id <= 9; ++id) {
      const auto ping = bus->ping(id);
      if (ping.link == hal::LinkStatus::kOk) {
        const auto* m = p::find_model(ping.model);
        jb["servos"].push_back({{"id", id}, {"model", m ? std::string(m->name) : "?"}});
      }
    }
    std::cout << "  scan " << std::setw(14) << name << jb["servos"].size() << " servos\n";
    report["buses"].push_back(jb);
    if (name.rfind("puppet", 0) == 0) {
      Arm a;
      a.bus = name;
      a.layout = p::find_layout(name == "puppet_middle" ? "av7" : "vx300s");
      for (const auto& s : a.layout->servos) {
        if (s.commanded) a.commanded.push_back(s.id);
      }
      std::vector<std::uint8_t> all;
      for (const auto& s : a.layout->servos)
        all.push_back(s.id);
      a.dxl = std::make_unique<hal::DxlBus>(std::move(bus.value()));
      a.goals = std::make_unique<hal::WriteGroup>(a.commanded, p::reg::kGoalPosition, 4);
      // Every servo including the shadows, whose faults would otherwise go unseen.
      a.state = std::make_unique<hal::ReadGroup>(all, p::reg::kPresentCurrent, 10, true);
      arms.push_back(std::move(a));
    }
  }

  // 2. Torque on and a slow wave on the followers, one sync write + one fast sync read per tick.
  for (auto& a : arms) {
    for (auto id : a.commanded)
      a.dxl->write_value(id, p::reg::kTorqueEnable, 1, 1);
  }
  const int ticks = static_cast<int>(d.seconds * d.rate);
  std::ofstream csv(fs::path(d.out) / "trajectory.csv");
  csv << "t,bus,id,goal,position,current_mA\n";
  std::cout << "driving the three follower arms for " << d.seconds << " s at " << d.rate
            << " Hz...\n";
  const auto period = std::chrono::duration<double>(1.0 / d.rate);
  auto next = std::chrono::steady_clock::now();
  for (int k = 0; k < ticks; ++k) {
    const double t = k / d.rate;
    for (auto& a : arms) {
      for (std::size_t i = 0; i < a.commanded.size(); ++i) {
        const auto* slot = p::find_slot(*a.layout, a.commanded[i]);
        const double mid = (slot->min_position + slot->max_position) / 2.0;
        const double amp = std::min(300.0, (slot->max_position - slot->min_position) / 4.0);
        const auto goal = static_cast<std::int32_t>(mid + amp * std::sin(2 * p::kPi * 0.5 * t + i));
        a.goals->set(i, goal);
        a.goal_of[a.commanded[i]] = goal;
      }
      const auto s = a.dxl->transact(*a.goals, *a.state);
      a.round_trip_ms.push_back(std::chrono::duration<double, std::milli>(s.elapsed).count());
      if (!s.all_ok()) ++a.failures;
      a.samples.resize(a.commanded.size());
      for (std::size_t c = 0; c < a.commanded.size(); ++c) {
        const auto idx = static_cast<std::size_t>(
            std::find(a.state->ids().begin(), a.state->ids().end(), a.commanded[c]) -
            a.state->ids().begin());
        a.samples[c].push_back(
            {static_cast<double>(a.goal_of[a.commanded[c]]),
             static_cast<double>(a.state->value(idx, p::reg::kPresentPosition, 4)),
             p::current_to_ma(a.state->value(idx, p::reg::kPresentCurrent, 2))});
      }
      for (std::size_t i = 0; i < a.state->ids().size(); ++i) {
        if (!a.state->reply(i).link_ok()) continue;
        const auto id = a.state->ids()[i];
        const auto* slot = p::find_slot(*a.layout, id);
        const auto master = slot->secondary_id != 255 ? slot->secondary_id : id;
        csv << t << "," << a.bus << "," << int{id} << "," << a.goal_of[master] << ","
            << a.state->value(i, p::reg::kPresentPosition, 4) << ","
            << p::current_to_ma(a.state->value(i, p::reg::kPresentCurrent, 2)) << "\n";
      }
    }
    next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(period);
    std::this_thread::sleep_until(next);
  }
  for (auto& a : arms) {
    for (auto id : a.commanded)
      a.dxl->write_value(id, p::reg::kTorqueEnable, 1, 0);
  }

  // 3. What happened, next to the wire-time limit of the same exchange.
  report["followers"] = json::array();
  std::cout
      << "\nbus            ticks  failed  round trip p50 / p99 / max (ms)   wire @1M  @4M (ms)\n";
  for (auto& a : arms) {
    const auto pc = percentiles(a.round_trip_ms);
    const std::size_t bytes =
        a.goals->request_bytes() + a.state->request_bytes() + a.state->reply_bytes();
    const double w1 =
        std::chrono::duration<double, std::milli>(hal::wire_time(bytes, 1000000)).count();
    const double w4 =
        std::chrono::duration<double, std::milli>(hal::wire_time(bytes, 4000000)).count();
    std::cout << std::left << std::setw(15) << a.bus << std::setw(7) << ticks << std::setw(8)
              << a.failures << std::fixed << std::setprecision(3) << std::setw(7) << pc.p50 << " / "
              << std::setw(7) << pc.p99 << " / " << std::setw(12) << pc.max << std::setw(10) << w1
              << w4 << "\n";
    json ja = {{"bus", a.bus},
               {"ticks", ticks},
               {"failed_ticks", a.failures},
               {"round_trip_ms", {{"p50", pc.p50}, {"p99", pc.p99}, {"max", pc.max}}},
               {"wire_ms_1M", w1},
               {"wire_ms_4M", w4},
               {"bytes_per_tick", bytes},
               {"counters",
                {{"transactions", a.dxl->bus_counters().transactions},
                 {"late_bytes", a.dxl->bus_counters().late_bytes},
                 {"bad_crc", a.dxl->parser_stats().bad_crc}}}};
    report["followers"].push_back(ja);
  }
  std::cout.unsetf(std::ios::fixed);
  write_plot(fs::path(d.out) / "trajectory.svg", arms, d.rate);
  const auto report_path = fs::path(d.out) / "demo.json";
  std::ofstream(report_path) << report.dump(2) << "\n";
  std::cout
      << "\nwrote " << report_path.string() << " (scan and timing) and "
      << (fs::path(d.out) / "trajectory.csv").string() << " (positions and currents per tick)\n"
      << "and " << (fs::path(d.out) / "trajectory.svg").string()
      << " (goal, position and current of every follower joint; open it in a browser)\n"
      << "The round trip runs over pseudo-terminals, so it is the host and kernel cost, not\n"
         "the wire: firmware-sim answers at once unless started with --wire-timing.\n"
         "The simulated AV-ALOHA is there to look at (avaloha sim render --task thread_needle);\n"
         "the scripted episode with active vision, recorded and filmed, replaces this demo\n"
         "with the demonstration issue.\n";
  if (d.json) print_json(report);
  sim->stop();
  std::size_t failed = 0;
  for (const auto& a : arms)
    failed += a.failures;
  return failed == 0 ? 0 : 1;
}

}  // namespace

void register_demo(CLI::App& app) {
  auto* demo = app.add_subcommand("demo", summary("demo"));
  auto d = std::make_shared<DemoOptions>();
  demo->add_flag("--bus", d->bus, "the bus demo: scan firmware-sim's buses, drive the followers");
  demo->add_option("--seconds", d->seconds, "--bus: how long to drive the arms")
      ->capture_default_str();
  demo->add_option("--rate", d->rate, "--bus: control rate in Hz")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 1000.0));
  demo->add_option("--out", d->out, "output folder")->capture_default_str();
  demo->add_flag("--json", d->json, "also print the report as JSON");
#ifdef AVALOHA_WITH_SIM_DEMO
  auto s = std::make_shared<SimDemoOptions>();
  demo->add_option("--task", s->task, "task of the scripted demonstration")->capture_default_str();
  demo->add_option("--seed", s->seed, "seed of its randomised start")->capture_default_str();
  demo->add_option("--width", s->width, "camera width")->check(CLI::Range(16, 1280));
  demo->add_option("--height", s->height, "camera height")->check(CLI::Range(16, 960));
  demo->callback([d, s] {
    if (d->bus) throw CLI::RuntimeError(run_demo(*d));
    s->out = d->out;
    s->json = d->json;
    run_subcommand("demo", [&] { return run_sim_demo(*s); });
  });
#else
  d->bus = true;  // a build without the simulation has only the bus demo
  demo->callback([d] { throw CLI::RuntimeError(run_demo(*d)); });
#endif
}

}  // namespace avaloha::cli
