// The controller registry and the built-in controller types with their episode rules.
#include "app/controller_registry.hpp"

#include <algorithm>
#include <map>
#include <utility>

#include "app/scripted_demo.hpp"
#include "app/teleop_inputs.hpp"
#include "host/controllers.hpp"
#include "host/episode_recorder.hpp"
#include "host/teleop.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

namespace {

namespace tp = host::teleop;

// A controller made by a function, with the default episode rules.
class PlainController final : public SessionController {
 public:
  explicit PlainController(ControllerFactory f) : factory_(std::move(f)) {}
  std::unique_ptr<host::Controller> make(const ControllerContext& ctx) override {
    return factory_(ctx, keep_);
  }

 private:
  ControllerFactory factory_;
  std::vector<std::shared_ptr<void>> keep_;  // outlives the controller the session owns
};

int arm_index(const Backend& b, const std::string& name) {
  for (std::size_t i = 0; i < b.arms.size(); ++i)
    if (b.arms[i]->name() == name) return static_cast<int>(i);
  return -1;
}

// replay: the rows are read when the session is made, before anything is opened.
class ReplayKind final : public SessionController {
 public:
  explicit ReplayKind(const ControllerConfig& c) {
    try {
      rows_ = c.rows.empty() ? read_number_rows(c.actions) : c.rows;
    } catch (const ConfigError& e) {
      throw ConfigError("controller.actions: " + std::string(e.what()));
    }
  }
  std::unique_ptr<host::Controller> make(const ControllerContext&) override {
    return std::make_unique<host::ReplayController>(std::move(rows_));
  }

 private:
  std::vector<std::vector<double>> rows_;
};

// scripted: the task's demonstrator from the world's start. Its episode is a demonstration only
// when the plan ran to its end; success is the full stage at the last tick.
class ScriptedKind final : public SessionController {
 public:
  std::unique_ptr<host::Controller> make(const ControllerContext& ctx) override {
    demo_ = std::make_unique<ScriptedDemo>(ctx.backend.sim->world(), ctx.backend.period_s,
                                           ctx.config.tail_s);
    return demo_->make_controller();
  }
  std::size_t planned_ticks() const noexcept override { return demo_ ? demo_->max_ticks() : 0; }
  EpisodeVerdict finish_episode(host::EpisodeWriter& e, const EpisodeEnd& end) override {
    e.set_attribute("max_stage", static_cast<std::int64_t>(end.max_stage));
    e.set_attribute("success", static_cast<std::int64_t>(end.stage == end.max_stage ? 1 : 0));
    // A demonstration that did not run to its end is no demonstration: it stays .partial.
    return end.stop == host::StopReason::kControllerFinished ? EpisodeVerdict::kKeep
                                                             : EpisodeVerdict::kLeavePartial;
  }

 private:
  std::unique_ptr<ScriptedDemo> demo_;  // owns the waypoints the controller plays
};

// Hands the episode only the ticks of a teleop episode (from the start gesture to the stop).
class TeleopGate final : public host::TickSink {
 public:
  TeleopGate(const tp::TeleopController& c, host::TickSink& inner) : c_(c), inner_(inner) {}
  void on_tick(const host::TickRecord& r) noexcept override {
    if (c_.recording()) inner_.on_tick(r);
  }
  bool failed() const noexcept override { return inner_.failed(); }

 private:
  const tp::TeleopController& c_;
  host::TickSink& inner_;
};

// teleop: the operator's input from a front end's source, a trace, or a recorded episode's
// input stream (read when the session is made). Its episode runs from the start gesture to the
// stop, carries the input as it came, and is kept unless nothing was recorded or it was thrown
// away.
class TeleopKind final : public SessionController {
 public:
  explicit TeleopKind(const ControllerRequest& q) : source_(q.teleop_source) {
    const TeleopConfig& t = q.run.controller.teleop;
    if (source_) return;
    // Leader arms alone (no headset, no controllers) need no input stream.
    const bool needs_input = t.head || t.hands == tp::Hands::kControllers;
    if (needs_input && t.trace.empty() && t.inputs_from.empty())
      throw ConfigError(
          "controller.teleop: give \"trace\" (a recorded input trace, CSV) or "
          "\"inputs_from\" (a teleop episode to replay)");
    if (!t.trace.empty())
      trace_ = read_teleop_trace(t.trace);
    else if (!t.inputs_from.empty())
      trace_ = read_teleop_inputs(t.inputs_from);
  }
  std::unique_ptr<host::Controller> make(const ControllerContext& ctx) override {
    std::vector<std::string> names;
    for (hal::Arm* a : ctx.backend.arms)
      names.emplace_back(a->name());
    const std::size_t trace_size = trace_.size();
    if (!source_) {
      own_source_ = std::make_unique<tp::TraceSource>(std::move(trace_));
      source_ = own_source_.get();
    }
    // Room for every message of the trace, or 10 minutes at 120 Hz.
    auto c = std::make_unique<tp::TeleopController>(
        teleop_arms(names), teleop_params(ctx.config.teleop, ctx.backend.period_s), *source_,
        std::max<std::size_t>(trace_size + 16, 72000));
    teleop_ = c.get();
    return c;
  }
  host::TickSink* episode_sink(host::TickSink& episode) override {
    gate_ = std::make_unique<TeleopGate>(*teleop_, episode);
    return gate_.get();
  }
  EpisodeVerdict finish_episode(host::EpisodeWriter& e, const EpisodeEnd&) override {
    // Nothing recorded (no start gesture) or thrown away by the operator: no episode.
    const auto& st = teleop_->status();
    if (st.episode_ticks == 0 || st.phase == tp::Phase::kDiscarded) return EpisodeVerdict::kDiscard;
    // The operator's input as it came (rejected messages too): the session replays from it.
    e.add_table("teleop/messages", teleop_log_columns(), teleop_log_values(teleop_->log()));
    e.set_attribute("teleop_phase", std::string(tp::phase_name(st.phase)));
    e.set_attribute("teleop_first_tick", teleop_->first_recorded_tick());
    e.set_attribute("teleop_dropped_messages", teleop_->log_dropped());
    return EpisodeVerdict::kKeep;
  }
  void report(nlohmann::json& r) const override {
    r["teleop"] = teleop_status_json(teleop_->status());
    r["teleop"]["first_recorded_tick"] = teleop_->first_recorded_tick();
  }
  tp::TeleopController* teleop() noexcept override { return teleop_; }

 private:
  std::vector<tp::TimedMessage> trace_;
  std::unique_ptr<tp::Source> own_source_;
  tp::Source* source_;
  tp::TeleopController* teleop_ = nullptr;  // owned by the session
  std::unique_ptr<TeleopGate> gate_;
};

using Registry = std::map<ControllerType, SessionControllerFactory>;

Registry builtins() {
  using C = ControllerType;
  auto plain = [](ControllerFactory f) -> SessionControllerFactory {
    return [f](const ControllerRequest&) { return std::make_unique<PlainController>(f); };
  };
  Registry r;
  r[C::kHold] = plain([](const ControllerContext&, auto&) -> std::unique_ptr<host::Controller> {
    return std::make_unique<host::HoldController>();
  });
  r[C::kReplay] = [](const ControllerRequest& q) {
    return std::make_unique<ReplayKind>(q.run.controller);
  };
  r[C::kLookAt] = plain([](const ControllerContext& ctx,
                           auto&) -> std::unique_ptr<host::Controller> {
    const ControllerConfig& c = ctx.config;
    const int arm = arm_index(ctx.backend, c.arm);
    if (arm < 0)
      throw ConfigError(ctx.where + ": controller.arm '" + c.arm + "' is not an arm of this run");
    return std::make_unique<host::GazeController>(arm, c.points, c.ticks_per_point, c.distance);
  });
  r[C::kWave] = plain([](const ControllerContext& ctx, auto&) -> std::unique_ptr<host::Controller> {
    return std::make_unique<host::WaveController>(ctx.config.amplitude, ctx.config.frequency_hz,
                                                  ctx.backend.period_s);
  });
  r[C::kScripted] = [](const ControllerRequest&) { return std::make_unique<ScriptedKind>(); };
  r[C::kTeleop] = [](const ControllerRequest& q) { return std::make_unique<TeleopKind>(q); };
  return r;
}

Registry& registry() {
  static Registry r = builtins();
  return r;
}

}  // namespace

void register_controller(ControllerType type, SessionControllerFactory factory) {
  registry()[type] = std::move(factory);
}

void register_controller(ControllerType type, ControllerFactory factory) {
  registry()[type] = [factory](const ControllerRequest&) {
    return std::make_unique<PlainController>(factory);
  };
}

bool has_controller(ControllerType type) {
  return registry().count(type) > 0;
}

std::unique_ptr<SessionController> plain_session_controller(ControllerFactory factory) {
  return std::make_unique<PlainController>(std::move(factory));
}

std::unique_ptr<SessionController> make_session_controller(const ControllerRequest& q) {
  const ControllerType type = q.run.controller.type;
  const auto it = registry().find(type);
  if (it == registry().end())
    throw ConfigError(q.where + ": controller.type " + std::string(name_of(type)) +
                      " is not in this program (a build without libtorch has no act)");
  try {
    return it->second(q);
  } catch (const ConfigError& e) {
    throw ConfigError(q.where + ": " + e.what());
  }
}

}  // namespace avaloha::app
