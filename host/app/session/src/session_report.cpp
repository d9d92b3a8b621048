// The report of a run (`avaloha run --json`, timing.json): what it was, how it stopped, its
// timing per stage, the safety guard's counters, and what each part adds.
#include <nlohmann/json.hpp>

#include "app/session.hpp"
#include "app/timing_report.hpp"
#include "host/episode_writer.hpp"
#include "host/lcm_telemetry.hpp"
#include "session_parts.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

using json = nlohmann::json;

json Session::report_json(const RunReport& r, const json& realtime) {
  Parts& p = *parts_;
  Backend& b = p.backend;
  const host::Loop& loop = *p.loop;
  const auto& t = loop.timing();
  const auto& sc = loop.safety();
  const double sim_s = static_cast<double>(t.ticks) * b.period_s;
  json report = {{"backend", std::string(name_of(b.kind))},
                 {"task", config_.task},
                 {"seed", config_.seed},
                 {"controller", p.controller->name()},
                 {"stop", host::stop_reason_name(r.stop)},
                 {"why", r.why},
                 {"ticks", t.ticks},
                 {"period_ms", p.lc.period_ns / 1e6},
                 {"cameras_rendered", b.cameras.size()},
                 {"real_time_factor", r.wall_s > 0 ? sim_s / r.wall_s : 0.0},
                 {"overruns", t.overruns},
                 {"skipped_ticks", t.skipped_ticks},
                 {"stage", r.stage},
                 {"realtime", realtime},
                 {"bus_workers", p.loop ? p.loop->bus_workers() : 0},
                 {"max_stale_ticks", p.lc.max_stale_ticks},
                 {"safety",
                  {{"non_finite_commands", sc.non_finite_commands},
                   {"limit_clips", sc.limit_clips},
                   {"step_clips", sc.step_clips},
                   {"envelope_clips", sc.envelope_clips},
                   {"watchdog_holds", sc.watchdog_holds},
                   {"stale_reads", sc.stale_reads},
                   {"stale_frames", sc.stale_frames},
                   {"late_exchanges", sc.late_exchanges},
                   {"ik_solves", sc.ik_solves},
                   {"ik_failures", sc.ik_failures}}},
                 {"stages", stages_json(t)},
                 {"trajectory", r.trajectory},
                 {"dropped_records", p.memory ? p.memory->dropped() : 0}};
  if (b.sim && b.sim->steps() > 0) {
    const double n = static_cast<double>(b.sim->steps());
    report["sim_ms_per_tick"] = {{"physics", b.sim->physics_ns() / n / 1e6},
                                 {"render", b.sim->render_ns() / n / 1e6}};
  }
  if (p.episode) {
    const double n = std::max<double>(1.0, static_cast<double>(p.episode->recorded()));
    report["episode_ms_per_tick"] = {
        {"copy_in_tick", p.episode->copy_ns() / n / 1e6},
        {config_.record.format == RecordFormat::kHdf5 ? "hdf5_write_thread" : "encode_threads",
         p.episode->write_ns() / n / 1e6}};
    report["episode"] = {{"path", r.episode_path},
                         {"recorded_ticks", p.episode->recorded()},
                         {"dropped_ticks", p.episode->dropped()},
                         {"format", name_of(config_.record.format)},
                         {"error", r.episode_error},
                         // From the episode's end to saved (the writer drained, files in place).
                         {"saved_s", r.episode_save_s},
                         {"partial", r.episode_path.empty() ? p.episode->partial_path() : ""}};
  }
  if (!r.black_box.empty()) report["black_box"] = r.black_box;
  p.kind->report(report);
  if (p.telemetry)
    report["telemetry"] = {{"published_ticks", p.telemetry->published()},
                           {"dropped_ticks", p.telemetry->dropped()}};
  if (b.fwsim) {
    try {
      const auto st = json::parse(b.fwsim->command("status"));
      if (st.contains("physics")) report["firmware_sim"] = st["physics"];
    } catch (const std::exception&) {
    }
  }
  if (!r.file_errors.empty()) report["file_errors"] = r.file_errors;
  return report;
}

}  // namespace avaloha::app
