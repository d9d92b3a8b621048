// The controller registry and the built-in controller types with their episode rules.
#include "app/controller_registry.hpp"

#include <algorithm>
#include <map>
#include <utility>

#include "app/dagger.hpp"
#include "app/scripted_demo.hpp"
#include "app/teleop_inputs.hpp"
#include "host/controllers.hpp"
#include "host/episode_recorder.hpp"
#include "host/shared_control.hpp"
#include "host/teleop.hpp"
#include "protocol/robot_description.hpp"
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
  explicit TeleopKind(const ControllerRequest& q, bool shared = false)
      : source_(q.teleop_source), shared_(shared) {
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
    tp::TeleopParams params = teleop_params(ctx.config.teleop, ctx.backend.period_s);
    params.shared = shared_;
    auto c = std::make_unique<tp::TeleopController>(teleop_arms(names), params, *source_,
                                                    std::max<std::size_t>(trace_size + 16, 72000));
    teleop_ = c.get();
    return c;
  }
  host::TickSink* episode_sink(host::EpisodeWriter& episode, std::size_t) override {
    gate_ = std::make_unique<TeleopGate>(*teleop_, episode);
    return gate_.get();
  }
  EpisodeVerdict finish_episode(host::EpisodeWriter& e, const EpisodeEnd&) override {
    // Nothing recorded (no start gesture) or thrown away by the operator: no episode.
    const auto& st = teleop_->status();
    if (st.episode_ticks == 0 || st.phase == tp::Phase::kDiscarded) return EpisodeVerdict::kDiscard;
    add_inputs(e);
    return EpisodeVerdict::kKeep;
  }
  // The operator's input as it came (rejected messages too): the session replays from it.
  void add_inputs(host::EpisodeWriter& e) const {
    const auto& st = teleop_->status();
    // The operator's input as it came (rejected messages too): the session replays from it.
    e.add_table("teleop/messages", teleop_log_columns(), teleop_log_values(teleop_->log()));
    e.set_attribute("teleop_phase", std::string(tp::phase_name(st.phase)));
    e.set_attribute("teleop_first_tick", teleop_->first_recorded_tick());
    e.set_attribute("teleop_dropped_messages", teleop_->log_dropped());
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
  bool shared_;
  tp::TeleopController* teleop_ = nullptr;  // owned by the session (or by SharedKind)
  std::unique_ptr<TeleopGate> gate_;
};

// Stages a shared-control tick's record (who commanded each recorded arm, from the tick's record;
// what the policy proposed, from the controller) before the episode takes the tick.
class SharedSink final : public host::TickSink {
 public:
  SharedSink(const tp::ControlRecord& c, host::EpisodeWriter& episode, std::size_t first,
             std::vector<int> joints)
      : c_(c), episode_(episode), first_(first), joints_(std::move(joints)) {
    int total = 0;
    for (int n : joints_)
      total += n;
    who_.assign(joints_.size(), 0.0);
    proposal_.assign(static_cast<std::size_t>(total), 0.0);
  }
  void on_tick(const host::TickRecord& r) noexcept override {
    const host::Command& p = c_.proposal();
    std::size_t k = 0;
    for (std::size_t a = 0; a < joints_.size(); ++a) {
      who_[a] = r.operated[a];  // as the loop wrote it (Command::operated)
      // An arm the policy gave no joints for (late chunk, a Cartesian goal): what it held.
      const bool joints = c_.proposal_valid() && p.valid[a];
      for (int j = 0; j < joints_[a]; ++j, ++k)
        proposal_[k] = joints ? p.q[a][static_cast<std::size_t>(j)] : r.command[k];
    }
    episode_.stage_extra(first_, who_);
    episode_.stage_extra(first_ + 1, proposal_);
    episode_.on_tick(r);
  }
  bool failed() const noexcept override { return episode_.failed(); }

 private:
  const tp::ControlRecord& c_;
  host::EpisodeWriter& episode_;
  std::size_t first_;
  std::vector<int> joints_;  // of the recorded arms (not the leaders)
  std::vector<double> who_, proposal_;
};

// The joints of a backend's recorded arms, as the recorder flattens them.
std::vector<int> recorded_joints(const Backend& b) {
  std::vector<int> out;
  for (hal::Arm* a : b.recorded_arms())
    out.push_back(a->joint_count());
  return out;
}

// What a shared or DAgger episode adds after the session's series: who commanded each recorded
// arm, and what the driver proposed for its joints.
std::vector<std::pair<std::string, int>> shared_extras(const Backend& b) {
  int joints = 0;
  const auto arms = recorded_joints(b);
  for (int n : arms)
    joints += n;
  return {{"intervention", static_cast<int>(arms.size())}, {"/policy_action", joints}};
}

// Shared control: the config's own type (act, scripted, ...) drives and the operator of its
// teleop block takes over. The episode is the whole run, with /observations/intervention (1
// where the operator commanded the arm) and /policy_action (what the driving controller
// proposed, held or not), the operator's input stream, and the driving type's own rules.
class SharedKind final : public SessionController {
 public:
  SharedKind(std::unique_ptr<SessionController> policy, const ControllerRequest& q)
      : policy_kind_(std::move(policy)), operator_kind_(q, true) {}
  std::unique_ptr<host::Controller> make(const ControllerContext& ctx) override {
    policy_ = policy_kind_->make(ctx);
    operator_ = operator_kind_.make(ctx);
    std::vector<std::string> names;
    for (hal::Arm* a : ctx.backend.arms)
      names.emplace_back(a->name());
    arms_ = recorded_joints(ctx.backend);
    auto c = std::make_unique<tp::SharedController>(*policy_, *operator_kind_.teleop(),
                                                    teleop_arms(names));
    shared_ = c.get();
    return c;
  }
  std::size_t planned_ticks() const noexcept override { return policy_kind_->planned_ticks(); }
  std::vector<std::pair<std::string, int>> extras(const Backend& b) const override {
    return shared_extras(b);
  }
  host::TickSink* episode_sink(host::EpisodeWriter& episode, std::size_t first_extra) override {
    sink_ = std::make_unique<SharedSink>(*shared_, episode, first_extra, arms_);
    return sink_.get();
  }
  EpisodeVerdict finish_episode(host::EpisodeWriter& e, const EpisodeEnd& end) override {
    if (operator_kind_.teleop()->status().phase == tp::Phase::kDiscarded)
      return EpisodeVerdict::kDiscard;
    operator_kind_.add_inputs(e);
    const auto& c = shared_->counters();
    e.set_attribute("shared_takeovers", c.takeovers);
    e.set_attribute("shared_handbacks", c.handbacks);
    std::int64_t operator_ticks = 0;
    for (auto t : c.operator_ticks)
      operator_ticks = std::max(operator_ticks, t);
    e.set_attribute("shared_operator_ticks", operator_ticks);
    return policy_kind_->finish_episode(e, end);
  }
  void report(nlohmann::json& r) const override {
    policy_kind_->report(r);
    operator_kind_.report(r);
    const auto& c = shared_->counters();
    r["shared"] = {{"driver", policy_->name()},
                   {"takeovers", c.takeovers},
                   {"handbacks", c.handbacks},
                   {"operator_ticks", c.operator_ticks},
                   {"policy_idle_ticks", c.policy_idle}};
  }
  tp::TeleopController* teleop() noexcept override { return operator_kind_.teleop(); }

 private:
  std::unique_ptr<SessionController> policy_kind_;
  TeleopKind operator_kind_;
  std::unique_ptr<host::Controller> policy_, operator_;  // the shared controller's two halves
  tp::SharedController* shared_ = nullptr;               // owned by the session
  std::vector<int> arms_;                                // joints of the recorded arms
  std::unique_ptr<SharedSink> sink_;
};

// DAgger in simulation: the config's own type drives, the task's demonstrator takes over on the
// rule. Recorded as shared control is (the demonstrator as the operator), plus the rule's counts.
class DaggerKind final : public SessionController {
 public:
  DaggerKind(std::unique_ptr<SessionController> policy, const DaggerConfig& c)
      : policy_kind_(std::move(policy)) {
    rule_.stall_s = c.stall_s;
    rule_.lost_s = c.lost_s;
  }
  std::unique_ptr<host::Controller> make(const ControllerContext& ctx) override {
    if (!ctx.backend.sim)
      throw ConfigError(ctx.where + ": controller.dagger needs the sim backend (its world)");
    policy_ = policy_kind_->make(ctx);
    const sim::World& world = ctx.backend.sim->world();
    expert_ = std::make_unique<RecoveringDemo>(world, ctx.backend.period_s, ctx.config.tail_s);
    auto c =
        std::make_unique<DaggerController>(*policy_, *expert_, world, ctx.backend.period_s, rule_);
    dagger_ = c.get();
    joints_ = recorded_joints(ctx.backend);
    return c;
  }
  std::size_t planned_ticks() const noexcept override { return policy_kind_->planned_ticks(); }
  std::vector<std::pair<std::string, int>> extras(const Backend& b) const override {
    return shared_extras(b);
  }
  host::TickSink* episode_sink(host::EpisodeWriter& episode, std::size_t first_extra) override {
    sink_ = std::make_unique<SharedSink>(*dagger_, episode, first_extra, joints_);
    return sink_.get();
  }
  EpisodeVerdict finish_episode(host::EpisodeWriter& e, const EpisodeEnd& end) override {
    const auto& c = dagger_->counters();
    e.set_attribute("dagger_takeovers", c.takeovers);
    e.set_attribute("dagger_handbacks", c.handbacks);
    e.set_attribute("dagger_stalls", c.stalls);
    e.set_attribute("dagger_losses", c.losses);
    e.set_attribute("dagger_expert_ticks", c.expert_ticks);
    e.set_attribute("max_stage", static_cast<std::int64_t>(end.max_stage));
    e.set_attribute("success", static_cast<std::int64_t>(end.stage == end.max_stage ? 1 : 0));
    return policy_kind_->finish_episode(e, end);
  }
  void report(nlohmann::json& r) const override {
    policy_kind_->report(r);
    const auto& c = dagger_->counters();
    r["dagger"] = {{"driver", policy_->name()},
                   {"takeovers", c.takeovers},
                   {"handbacks", c.handbacks},
                   {"stalls", c.stalls},
                   {"losses", c.losses},
                   {"expert_ticks", c.expert_ticks},
                   {"stall_s", rule_.stall_s},
                   {"lost_s", rule_.lost_s},
                   {"continued", expert_->continued()}};
  }

 private:
  std::unique_ptr<SessionController> policy_kind_;
  DaggerRule rule_;
  std::unique_ptr<host::Controller> policy_;
  std::unique_ptr<RecoveringDemo> expert_;
  DaggerController* dagger_ = nullptr;  // owned by the session
  std::vector<int> joints_;
  std::unique_ptr<SharedSink> sink_;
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
    auto kind = it->second(q);
    if (q.run.controller.shared) return std::make_unique<SharedKind>(std::move(kind), q);
    if (q.run.controller.dagger)
      return std::make_unique<DaggerKind>(std::move(kind), *q.run.controller.dagger);
    return kind;
  } catch (const ConfigError& e) {
    throw ConfigError(q.where + ": " + e.what());
  }
}

}  // namespace avaloha::app
