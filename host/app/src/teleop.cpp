// Teleoperation in sessions: traces, recorded inputs, parameters and status.
#include "app/teleop.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>

#include "app/scripted.hpp"
#include "app/session.hpp"
#include "host/episode_reader.hpp"
#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

namespace tp = host::teleop;

std::vector<tp::TimedMessage> read_teleop_trace(const std::string& path) {
  const auto rows = read_number_rows(path, 1 + tp::kMessageWidth, true);
  std::vector<tp::TimedMessage> out;
  out.reserve(rows.size());
  std::int64_t last = 0;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    tp::TimedMessage m;
    const std::string at = path + " message " + std::to_string(i + 1);
    if (!std::isfinite(rows[i][0]) || rows[i][0] < 0 || rows[i][0] > 1e12 ||
        (m.arrive_ns = std::llround(rows[i][0] * 1e6)) < last)
      throw ConfigError(at +
                        ": arrive_ms must be a time from the run's start that does not go back");
    last = m.arrive_ns;
    if (!tp::from_row(std::span<const double>(rows[i]).subspan(1), m.message))
      throw ConfigError(at +
                        ": seq, tracked and buttons must be whole numbers >= 0 (tracked 0..7)");
    out.push_back(m);
  }
  return out;
}

void write_teleop_trace(const std::string& path, const std::vector<tp::TimedMessage>& messages) {
  std::ofstream f(path);
  f.precision(17);
  f << "# arrive_ms";
  const char* const* cols = tp::message_columns();
  for (int k = 0; k < tp::kMessageWidth; ++k)
    f << "," << cols[k];
  f << "\n";
  std::array<double, tp::kMessageWidth> row{};
  for (const auto& m : messages) {
    tp::to_row(m.message, row);
    f << static_cast<double>(m.arrive_ns) / 1e6;
    for (double v : row)
      f << "," << v;
    f << "\n";
  }
  f.close();
  if (!f) throw ConfigError("cannot write " + path);
}

std::vector<std::string> teleop_log_columns() {
  std::vector<std::string> c = {"tick", "arrive_ns", "rejection"};
  const char* const* cols = tp::message_columns();
  for (int k = 0; k < tp::kMessageWidth; ++k)
    c.emplace_back(cols[k]);
  return c;
}

std::vector<double> teleop_log_values(const std::vector<tp::LoggedMessage>& log) {
  std::vector<double> v(log.size() * kLogWidth);
  for (std::size_t i = 0; i < log.size(); ++i) {
    double* row = v.data() + i * kLogWidth;
    row[0] = static_cast<double>(log[i].tick);
    row[1] = static_cast<double>(log[i].arrive_ns);  // exact below 2^53 ns (104 days)
    row[2] = static_cast<double>(log[i].rejection);
    tp::to_row(log[i].message, std::span<double>(row + 3, tp::kMessageWidth));
  }
  return v;
}

std::vector<tp::TimedMessage> read_teleop_inputs(const std::string& episode) {
  std::int64_t rows = 0;
  int cols = 0;
  std::vector<double> v;
  try {
    const host::EpisodeReader r(episode);
    v = r.matrix("teleop/messages", rows, cols);
  } catch (const std::runtime_error& e) {
    throw ConfigError(std::string(e.what()) + " (inputs_from needs an episode recorded by teleop)");
  }
  if (cols != kLogWidth)
    throw ConfigError(episode + ": /teleop/messages has " + std::to_string(cols) +
                      " columns, expected " + std::to_string(kLogWidth));
  std::vector<tp::TimedMessage> out;
  for (std::int64_t i = 0; i < rows; ++i) {
    const double* row = v.data() + i * kLogWidth;
    tp::TimedMessage m;
    m.arrive_ns = static_cast<std::int64_t>(row[1]);
    if (!tp::from_row(std::span<const double>(row + 3, tp::kMessageWidth), m.message) ||
        (!out.empty() && m.arrive_ns < out.back().arrive_ns))
      throw ConfigError(episode + ": /teleop/messages row " + std::to_string(i) + " is damaged");
    out.push_back(m);  // rejected ones too: the replay must turn them away again
  }
  return out;
}

std::vector<tp::TimedMessage> demo_head_trace(double seconds, double rate_hz, bool at_zero) {
  const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
  const kin::Pose camera = chain.fk(at_zero ? kin::JointVector(kin::JointVector::Zero(chain.dof()))
                                            : kin::home_pose(kin::ArmId::kMiddle),
                                    chain.ee_frame());
  std::vector<tp::TimedMessage> out;
  const double dt = 1.0 / rate_hz;
  for (int k = 0; k * dt <= seconds; ++k) {
    const double t = k * dt;
    // Smooth in and out of the motion, which starts after the start button.
    const double w =
        std::clamp((t - 0.8) / 0.8, 0.0, 1.0) * std::clamp((seconds - 0.4 - t) / 0.8, 0.0, 1.0);
    const double yaw = w * 0.35 * std::sin(2 * M_PI * t / 4.0);
    const double pitch = w * 0.15 * std::sin(2 * M_PI * t / 2.5);
    const double lean = w * 0.03 * (1 - std::cos(2 * M_PI * t / 5.0));
    kin::Pose head;
    head.rot = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * camera.rot *
               Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY());
    head.pos = Eigen::Vector3d(0, 0, 1.6) + head.rot.col(0) * lean;
    tp::TimedMessage m;
    m.arrive_ns = std::llround(t * 1e9);
    m.message.seq = k + 1;
    m.message.stamp_ms = 1000.0 + t * 1e3;
    m.message.tracked = tp::kHeadTracked;
    m.message.head = tp::from_robot(head);
    m.message.buttons =
        (t >= 0.3 && t < 0.4 ? tp::kButtonA : 0u) | (t >= seconds - 0.1 ? tp::kButtonB : 0u);
    out.push_back(m);
  }
  return out;
}

namespace {

// Wraps the demonstrator's controller and writes down, every tick, the operator whose poses are
// where the demonstrator had the arms commanded: the loop's targets after its IK stage and guard
// (continuous, as a person moves; the plan's own waypoints start away from the start pose).
class OperatorRecorder final : public host::Controller {
 public:
  OperatorRecorder(std::unique_ptr<host::Controller> inner, std::vector<tp::TimedMessage>& out,
                   double period_s)
      : inner_(std::move(inner)),
        out_(out),
        period_ns_(std::llround(period_s * 1e9)),
        chains_{kin::Chain::builtin(kin::ArmId::kLeft), kin::Chain::builtin(kin::ArmId::kRight),
                kin::Chain::builtin(kin::ArmId::kMiddle)} {}
  const char* name() const noexcept override { return "scripted"; }
  void start(const host::TickInput& first) override { inner_->start(first); }
  bool decide(const host::TickInput& in, host::Command& cmd) noexcept override {
    // The targets the arms hold now: what the demonstrator commanded last tick (at tick 0 the
    // start pose, where the teleop mapping anchors on button A).
    tp::Message m;
    m.seq = in.tick + 1;
    m.stamp_ms = static_cast<double>(in.tick * period_ns_) / 1e6;
    m.tracked = tp::kHeadTracked | tp::kLeftTracked | tp::kRightTracked;
    m.grip = {1.0, 1.0};
    m.head = tp::from_robot(fk(2, in.targets[2]));
    m.left = tp::from_robot(fk(0, in.targets[0]) * kin::inverse(tp::grip_to_site(0)));
    m.right = tp::from_robot(fk(1, in.targets[1]) * kin::inverse(tp::grip_to_site(1)));
    m.trigger = {1.0 - in.targets[0][6], 1.0 - in.targets[1][6]};  // trigger pulled = closed
    m.buttons = in.tick == 0 ? tp::kButtonA : 0u;
    out_.push_back(tp::TimedMessage{in.tick * period_ns_, m});
    return inner_->decide(in, cmd);
  }
  bool finished() const noexcept override { return inner_->finished(); }
  void finish(std::int64_t ticks) {
    tp::TimedMessage last = out_.back();
    last.arrive_ns = ticks * period_ns_;
    last.message.seq += 1;
    last.message.stamp_ms = static_cast<double>(last.arrive_ns) / 1e6;
    last.message.buttons = tp::kButtonB;
    out_.push_back(last);
  }

 private:
  kin::Pose fk(int a, const std::array<double, hal::kMaxArmJoints>& q) const {
    return tp::end_effector(chains_[static_cast<std::size_t>(a)], q);
  }

  std::unique_ptr<host::Controller> inner_;
  std::vector<tp::TimedMessage>& out_;
  std::int64_t period_ns_;
  std::array<kin::Chain, 3> chains_;
};

}  // namespace

std::vector<tp::TimedMessage> demonstrator_trace(const std::string& task, std::uint64_t seed) {
  if (!sim::has_demonstrator(task))
    throw ConfigError("task " + task + " has no scripted demonstrator to record an operator from");
  EpisodeRequest req;
  req.task = task;
  req.seed = seed;
  std::vector<tp::TimedMessage> out;
  OperatorRecorder* recorder = nullptr;
  std::shared_ptr<ScriptedDemo> demo;
  Session session(scripted_run_config(req), "demonstrator " + task, nullptr,
                  [&](const ControllerContext& ctx, std::vector<std::shared_ptr<void>>& keep) {
                    demo = std::make_shared<ScriptedDemo>(ctx.backend.sim->world(),
                                                          ctx.backend.period_s, req.tail_s);
                    keep.push_back(demo);
                    auto r = std::make_unique<OperatorRecorder>(demo->make_controller(), out,
                                                                ctx.backend.period_s);
                    recorder = r.get();
                    return r;
                  });
  const RunReport r = session.run();
  if (!r.ok) throw ConfigError("the demonstrator of " + task + " did not run: " + r.why);
  recorder->finish(r.ticks);
  return out;
}

std::vector<tp::TimedMessage> demonstrator_traces(const std::string& task, std::uint64_t seed,
                                                  int episodes) {
  std::vector<tp::TimedMessage> out;
  for (int n = 0; n < episodes; ++n) {
    const auto one = demonstrator_trace(task, seed + static_cast<std::uint64_t>(n));
    // After the last one's B by one message interval; seq and stamps go on counting up.
    const std::int64_t shift =
        out.empty() ? 0 : out.back().arrive_ns + (one[1].arrive_ns - one[0].arrive_ns);
    const std::int64_t seq = out.empty() ? 0 : out.back().message.seq;
    for (tp::TimedMessage m : one) {
      m.arrive_ns += shift;
      m.message.seq += seq;
      m.message.stamp_ms += static_cast<double>(shift) / 1e6;
      out.push_back(m);
    }
  }
  return out;
}

RunConfig demonstrator_teleop_config(const std::string& task, std::uint64_t seed,
                                     const std::string& trace) {
  EpisodeRequest req;
  req.task = task;
  req.seed = seed;
  RunConfig c = scripted_run_config(req);
  c.controller = ControllerConfig{};
  c.controller.type = "teleop";
  c.controller.teleop.trace = trace;
  c.controller.teleop.hands = "controllers";
  c.record.all_qpos = false;
  // The trace holds the demonstrator's commanded poses, in which its IK's sag compensation is
  // already: a second integral would count it twice.
  c.ik.position_integral = 0;
  return c;
}

tp::TeleopArms teleop_arms(const std::vector<std::string>& names) {
  tp::TeleopArms a;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const int k = static_cast<int>(i);
    if (names[i] == "middle") a.av = k;
    if (names[i] == "left") a.follower[0] = k;
    if (names[i] == "right") a.follower[1] = k;
    if (names[i] == "leader_left") a.leader[0] = k;
    if (names[i] == "leader_right") a.leader[1] = k;
  }
  return a;
}

tp::TeleopParams teleop_params(const TeleopConfig& c, double period_s) {
  tp::TeleopParams p;
  p.hands = c.hands == "leaders" ? tp::Hands::kLeaders
            : c.hands == "hold"  ? tp::Hands::kHold
                                 : tp::Hands::kControllers;
  p.head = c.head;
  p.head_clutch = c.head_clutch == "grip" ? tp::HeadClutch::kGrip : tp::HeadClutch::kAlways;
  p.stale_ms = c.stale_ms;
  p.stop_ms = c.stop_ms;
  p.head_catchup_rad_s = c.head_catchup_rad_s;
  p.head_catchup_m_s = c.head_catchup_m_s;
  p.max_episode_ticks = c.episode_s > 0 ? std::llround(c.episode_s / period_s) : 0;
  return p;
}

void prepare_browser_session(RunConfig& config, const std::string& where) {
  TeleopConfig& t = config.controller.teleop;
  if (!t.trace.empty() || !t.inputs_from.empty())
    throw ConfigError(where +
                      ": --browser takes the input from the headset: drop "
                      "controller.teleop.trace / inputs_from");
  if (!t.browser) t.browser = BrowserConfig{};
  config.wall_paced = true;  // a person in the loop sees the simulation in real time
  if (config.backend == "sim" && t.browser->synthetic_width == 0)
    config.cameras.render = true;  // the eyes are rendered cameras
}

nlohmann::json teleop_status_json(const tp::Status& s) {
  return {{"phase", tp::phase_name(s.phase)},
          {"tick", s.tick},
          {"episode_ticks", s.episode_ticks},
          {"input", s.input},
          {"stale", s.stale},
          {"age_ms", s.age_ms},
          {"head_engaged", s.head_engaged},
          {"hands_engaged", {s.hand_engaged[0], s.hand_engaged[1]}},
          {"head_out_of_sync", s.head_out_of_sync},
          {"hands_out_of_sync", {s.hand_out_of_sync[0], s.hand_out_of_sync[1]}},
          {"start_ready", s.start_ready},
          {"head_error_m", s.head_error_m},
          {"head_error_rad", s.head_error_rad},
          {"head_pitch_off_rad", s.head_pitch_off_rad},
          {"accepted", s.gate.accepted},
          {"rejected",
           {{"non_finite", s.gate.non_finite},
            {"out_of_order", s.gate.out_of_order},
            {"jump", s.gate.jumps},
            {"out_of_range", s.gate.out_of_range}}},
          {"stale_ticks", s.stale_ticks},
          {"reanchors", s.reanchors},
          {"head_catchups", s.head_catchups},
          {"starts_refused", s.starts_refused}};
}

}  // namespace avaloha::app
