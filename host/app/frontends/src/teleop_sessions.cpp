// Teleoperation's front-end work: a head trace to try it with, an operator recorded from the
// scripted demonstrator (a session), and a config made ready for the headset page.
#include "app/teleop_sessions.hpp"

#include <algorithm>
#include <cmath>

#include "app/scripted_demo.hpp"
#include "app/scripted_episode.hpp"
#include "app/session.hpp"
#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

namespace tp = host::teleop;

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
  c.controller.type = ControllerType::kTeleop;
  c.controller.teleop.trace = trace;
  c.controller.teleop.hands = host::teleop::Hands::kControllers;
  c.record.all_qpos = false;
  // The trace holds the demonstrator's commanded poses, in which its IK's sag compensation is
  // already: a second integral would count it twice.
  c.ik.position_integral = 0;
  return c;
}

void prepare_browser_session(RunConfig& config, const std::string& where) {
  TeleopConfig& t = config.controller.teleop;
  if (!t.trace.empty() || !t.inputs_from.empty())
    throw ConfigError(where +
                      ": --browser takes the input from the headset: drop "
                      "controller.teleop.trace / inputs_from");
  if (!t.browser) t.browser = BrowserConfig{};
  config.wall_paced = true;  // a person in the loop sees the simulation in real time
  if (config.backend == BackendKind::kSim && t.browser->synthetic_width == 0)
    config.cameras.render = true;  // the eyes are rendered cameras
}

}  // namespace avaloha::app
