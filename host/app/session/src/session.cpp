// Sessions: the backend, controller, IK stage and sinks of a run config assembled, the loop run
// over them, and what it leaves behind (episode, trajectory, timing report, black box).
#include "app/session.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <utility>

#include "app/episode_formats.hpp"
#include "app/timing_report.hpp"
#include "host/episode_recorder.hpp"
#include "host/kin_solver.hpp"
#include "host/lcm_telemetry.hpp"
#include "host/realtime.hpp"
#include "protocol/robot_description.hpp"
#include "session_parts.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

// The loop's settings: the period, limits and the safety envelope's speeds joint by joint from
// the robot description (the positions come from each arm's own limits: the model's in
// simulation, the servos' after calibration).
host::LoopConfig loop_config(const RunConfig& c, const Backend& b) {
  host::LoopConfig lc;
  lc.period_ns = static_cast<std::int64_t>(std::llround(b.period_s * 1e9));
  lc.max_ticks = c.ticks;
  lc.max_step = c.max_step_rad.value_or(lc.max_step);
  for (std::size_t a = 0; a < b.arms.size() && a < lc.envelope.size(); ++a)
    for (int j = 0; j < b.arms[a]->joint_count() && j < hal::kMaxArmJoints; ++j) {
      const auto m = protocol::motion_limits(b.arms[a]->joint_name(j));
      auto& e = lc.envelope[a][static_cast<std::size_t>(j)];
      e.max_velocity = m.velocity * c.speed_scale;
      e.max_acceleration = m.acceleration * c.speed_scale;
    }
  // Stale reads in a row before a safe stop: a time (200 ms, the servos' own Bus Watchdog), so a
  // faster loop is not stopped by a hiccup a 50 Hz one rides out; never fewer than the loop's 10.
  constexpr double kStaleBoundS = 0.2;
  lc.max_stale_ticks = c.max_stale_ticks.value_or(
      std::max(lc.max_stale_ticks, static_cast<int>(std::ceil(kStaleBoundS / b.period_s - 1e-9))));
  lc.watchdog_ticks = c.watchdog_ticks.value_or(lc.watchdog_ticks);
  lc.stop_on_sink_failure = c.record.on_error == OnRecordError::kStop;
  lc.parallel_buses = c.parallel_buses;
  return lc;
}

// The IK stage: every arm with a chain (the simulated arms) takes Cartesian targets.
std::unique_ptr<host::KinSolver> ik_stage(const IkConfig& c, const Backend& b) {
  std::vector<std::string_view> names;
  for (hal::Arm* a : b.arms)
    names.push_back(a->name());
  auto ik = std::make_unique<host::KinSolver>(host::KinSolver::for_arm_names(names));
  ik->set_position_integral(c.position_integral);
  ik->set_manipulator_dls(c.manipulator_dls);
  if (c.av_gain) ik->set_av_gains(*c.av_gain, b.period_s);
  if (c.forearm_roll_limit > 0)
    for (std::size_t a = 0; a < names.size(); ++a)
      if (const auto* d = protocol::find_arm(names[a]);
          d && d->role == protocol::ArmRole::kFollower)
        ik->narrow_limits(static_cast<int>(a), d->joint_index("forearm_roll"),
                          -c.forearm_roll_limit, c.forearm_roll_limit);
  return ik;
}

host::EpisodeInfo episode_info(const RunConfig& c, const Backend& b) {
  host::EpisodeInfo info;
  info.path = c.record.format == RecordFormat::kHdf5 ? host::next_numbered_path(c.record.episode)
                                                     : c.record.episode;
  info.task = c.task;
  info.seed = c.seed;
  info.fps = 1.0 / b.period_s;
  info.sim = b.kind != BackendKind::kDxl;
  info.backend = std::string(name_of(b.kind));
  for (hal::Arm* a : b.recorded_arms())  // the robot's joints, not the leaders'
    for (int j = 0; j < a->joint_count(); ++j)
      info.joint_names.push_back(protocol::qualified_joint(a->name(), a->joint_name(j)));
  for (hal::Camera* cam : b.cameras)
    info.cameras.push_back({std::string(cam->name()), cam->width(), cam->height()});
  info.compression = c.record.compression;
  info.queue_ticks = c.record.queue_ticks;
  info.wait_when_full = b.clock->simulated();
  info.durable = c.record.durable;
  info.flush_s = c.record.flush_s;
  if (c.record.all_qpos && b.sim) info.extras = {{"all_qpos", b.sim->world().qpos_count()}};
  return info;
}

std::map<RecordFormat, EpisodeWriterFactory>& formats() {
  static std::map<RecordFormat, EpisodeWriterFactory> f;
  return f;
}

}  // namespace

void register_episode_format(RecordFormat format, EpisodeWriterFactory factory) {
  formats()[format] = std::move(factory);
}

bool has_episode_format(RecordFormat format) {
  return format == RecordFormat::kHdf5 || formats().count(format) > 0;
}

std::unique_ptr<host::EpisodeWriter> make_episode_writer(const host::EpisodeInfo& info,
                                                         const RecordConfig& record) {
  if (record.format == RecordFormat::kHdf5) return std::make_unique<host::EpisodeRecorder>(info);
  const auto f = formats().find(record.format);
  if (f == formats().end())
    throw ConfigError("record.format \"" + std::string(name_of(record.format)) +
                      "\": this program was built without it (use avaloha, which has it)");
  return f->second(info, record);
}

Session::Session(const RunConfig& config, std::string where, SessionHooks* hooks,
                 ControllerFactory controller, host::teleop::Source* teleop_source)
    : config_(config), where_(std::move(where)), hooks_(hooks), parts_(std::make_unique<Parts>()) {
  config_.validate(where_);
  Parts& p = *parts_;
  // What can be wrong in files (a trace, actions) is read before any process or port is opened.
  p.kind = controller ? plain_session_controller(std::move(controller))
                      : make_session_controller({config_, where_, teleop_source});
  p.backend = make_backend(config_, where_);
  Backend& b = p.backend;
  if (hooks_) hooks_->wrap(b);
  p.lc = loop_config(config_, b);
  p.ik = ik_stage(config_.ik, b);
  try {
    p.controller = p.kind->make(ControllerContext{config_.controller, b, p.lc, where_});
  } catch (const ConfigError&) {
    throw;
  } catch (const std::exception& e) {
    throw ConfigError(where_ + ": controller (" + std::string(name_of(config_.controller.type)) +
                      "): " + e.what());
  }
  if (!config_.out.empty()) {
    fs::create_directories(config_.out);
    // A run that dies must not leave the last run's report looking like its own.
    fs::remove(fs::path(config_.out) / "timing.json");
  }
  if (!config_.record.episode.empty()) try {
      host::EpisodeInfo info = episode_info(config_, b);
      for (auto& e : p.kind->extras(b))
        info.extras.push_back(std::move(e));
      p.episode = make_episode_writer(info, config_.record);
    } catch (const ConfigError& e) {
      throw ConfigError(where_ + ": record: " + e.what());
    } catch (const std::runtime_error& e) {
      throw ConfigError(where_ + ": record: " + e.what());
    }
  if (config_.telemetry) try {
      host::TelemetryConfig tc;
      tc.url = config_.telemetry->url;
      tc.prefix = config_.telemetry->prefix;
      tc.log_path = host::next_numbered_path(config_.telemetry->log);
      p.telemetry = std::make_unique<host::LcmTelemetry>(tc);
    } catch (const std::runtime_error& e) {
      throw ConfigError(where_ + ": " + e.what());
    }
  assemble_loop();
}

// The sinks in their order (the stage sink first: it stages the tick's all_qpos row before the
// recorder takes it) and the loop over them.
void Session::assemble_loop() {
  Parts& p = *parts_;
  Backend& b = p.backend;
  // Enough rows for the run: the ticks asked for, or what the controller plans.
  std::size_t capacity = config_.ticks > 0 ? static_cast<std::size_t>(config_.ticks) : 0;
  if (capacity == 0) capacity = p.kind->planned_ticks();
  if (capacity == 0) capacity = 100000;
  if (!config_.out.empty()) p.memory = std::make_unique<detail::MemoryRecorder>(capacity);
  p.stages =
      std::make_unique<detail::StageSink>(b.sim ? &b.sim->world() : nullptr, capacity,
                                          config_.record.all_qpos ? p.episode.get() : nullptr);
  host::TickSink* episode_sink =
      p.episode ? p.kind->episode_sink(*p.episode, config_.record.all_qpos && b.sim ? 1 : 0)
                : nullptr;
  p.tee = std::make_unique<host::TeeSink>(
      std::vector<host::TickSink*>{p.stages.get(), p.memory.get(), episode_sink, p.telemetry.get(),
                                   hooks_ ? hooks_->sink() : nullptr});
  p.loop =
      std::make_unique<host::Loop>(p.lc, b.arms, b.cameras, *b.clock, *p.controller, p.tee.get());
  p.loop->set_cartesian_solver(p.ik.get());
}

Session::~Session() = default;

Backend& Session::backend() noexcept {
  return parts_->backend;
}
const host::Loop& Session::loop() const noexcept {
  return *parts_->loop;
}
host::teleop::TeleopController* Session::teleop() noexcept {
  return parts_->kind->teleop();
}
host::LcmTelemetry* Session::telemetry() noexcept {
  return parts_->telemetry.get();
}
int Session::latest_stage() const noexcept {
  return parts_->stages ? parts_->stages->last() : -1;
}

RunReport Session::run(const std::atomic<bool>* stop) {
  Parts& p = *parts_;
  Backend& b = p.backend;
  RunReport r;
  const host::RealtimeResult rt = host::apply_realtime(config_.realtime);
  const json realtime = {{"granted", rt.granted}, {"refused", rt.refused}};
  if (!rt.ok) {
    r.why = "realtime.mode is \"require\" and not everything was granted: not starting (" +
            (rt.refused.empty() ? std::string("?") : rt.refused.front()) + ")";
    r.json = {{"stop", host::stop_reason_name(r.stop)}, {"why", r.why}, {"realtime", realtime}};
    return r;
  }
  const hal::MonotonicClock wall;
  const std::int64_t started = wall.now_ns();
  r.stop = p.loop->run(stop);
  r.wall_s = static_cast<double>(wall.now_ns() - started) / 1e9;
  r.why = p.loop->why();
  r.ticks = p.loop->ticks();
  if (p.telemetry) p.telemetry->drain();  // every tick out, so a hook's last words come after
  if (hooks_) hooks_->stopping();
  if (p.telemetry) p.telemetry->finish();
  r.stages = p.stages->stages();
  // The stage of a run is the stage at its last recorded tick, where the backend knows it every
  // tick (sim): what the episode holds, what a replay of it reaches, what a policy is judged on.
  r.stage = r.stages.empty() ? b.stage() : r.stages.back();
  if (b.sim) r.max_stage = b.sim->world().max_stage();
  finish_episode(r);
  const bool loop_ok = r.stop == host::StopReason::kTicksDone ||
                       r.stop == host::StopReason::kControllerFinished ||
                       r.stop == host::StopReason::kStopRequested;
  r.ok = loop_ok && r.episode_error.empty();
  write_files(r);
  json report = report_json(r, realtime);
  if (hooks_) hooks_->report(*p.loop, p.controller->name(), report);
  if (!config_.out.empty()) {
    r.timing_file = (fs::path(config_.out) / "timing.json").string();
    if (!detail::write_file(r.timing_file, report.dump(2) + "\n", r.file_errors))
      r.timing_file.clear();
  }
  if (!r.file_errors.empty()) r.ok = false;
  r.json = std::move(report);
  return r;
}

// The episode's end: the stop and stage attributes, then the controller's rules say what else it
// carries and whether it is kept; a run that never started leaves no 0-tick episode behind.
void Session::finish_episode(RunReport& r) {
  Parts& p = *parts_;
  if (!p.episode) return;
  host::EpisodeWriter& e = *p.episode;
  e.set_attribute("stop", host::stop_reason_name(r.stop));
  if (r.stage >= 0) e.set_attribute("stage", static_cast<std::int64_t>(r.stage));
  EpisodeVerdict verdict = p.kind->finish_episode(e, EpisodeEnd{r.stop, r.stage, r.max_stage});
  // A failed attempt that is not wanted is never written: a dataset gets only what it keeps.
  if (!config_.record.keep_failed && verdict == EpisodeVerdict::kKeep && r.max_stage > 0 &&
      r.stage != r.max_stage)
    verdict = EpisodeVerdict::kDiscard;
  if (r.stop == host::StopReason::kStartFailed || verdict == EpisodeVerdict::kDiscard) {
    e.discard();
  } else if (verdict == EpisodeVerdict::kKeep) {
    const hal::MonotonicClock wall;
    const std::int64_t t0 = wall.now_ns();
    if (e.finish())
      r.episode_path = e.path();
    else
      r.episode_error = e.error();
    r.episode_save_s = static_cast<double>(wall.now_ns() - t0) / 1e9;
  }
  r.recorded_ticks = e.recorded();
  r.episode_write_s = static_cast<double>(e.write_ns()) / 1e9;
}

// The black box of a run that ended on a fault, and every tick as trajectory.csv.
void Session::write_files(RunReport& r) {
  Parts& p = *parts_;
  const fs::path out(config_.out);
  const bool faulted = r.stop != host::StopReason::kTicksDone &&
                       r.stop != host::StopReason::kControllerFinished &&
                       r.stop != host::StopReason::kStopRequested;
  if (!config_.out.empty() && faulted && r.stop != host::StopReason::kStartFailed &&
      r.stop != host::StopReason::kSinkFailed) {
    r.black_box = (out / "black_box.json").string();
    if (!detail::write_file(r.black_box, detail::black_box_text(*p.loop, p.backend), r.file_errors))
      r.black_box.clear();
  }
  if (p.memory && r.stop != host::StopReason::kStartFailed) {
    r.trajectory = (out / "trajectory.csv").string();
    if (!detail::write_file(r.trajectory,
                            detail::trajectory_text(p.backend.joint_names(), p.memory->rows()),
                            r.file_errors))
      r.trajectory.clear();
  }
}

}  // namespace avaloha::app
