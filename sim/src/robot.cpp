// The simulated HAL backend: arms are slices of the world's control vector, cameras render after
// each step, and the clock steps the world when asked to sleep.
#include "sim/robot.hpp"

#include <cmath>

#include "protocol/robot_description.hpp"

namespace avaloha::sim {

class SimRobot::ArmImpl final : public hal::Arm {
 public:
  ArmImpl(SimRobot& robot, const protocol::ArmDescription& arm)
      : robot_(robot), arm_(arm), first_(arm.first_control) {
    const mjModel* m = robot.world_.model();
    for (int j = 0; j < kCount; ++j) {
      const std::string n(arm.model_joints[static_cast<std::size_t>(j)]);
      if (n.ends_with("gripper")) {  // normalised
        lower_[j] = 0;
        upper_[j] = 1;
        continue;
      }
      const int id = mj_name2id(m, mjOBJ_JOINT, n.c_str());
      lower_[j] = m->jnt_range[2 * id];
      upper_[j] = m->jnt_range[2 * id + 1];
    }
  }
  std::string_view name() const noexcept override { return arm_.name; }
  int joint_count() const noexcept override { return kCount; }
  // The description's names, the same on every backend ("waist"; "wrist_1" on the AV arm).
  std::string_view joint_name(int j) const noexcept override {
    return arm_.joints[static_cast<std::size_t>(j)];
  }
  void limits(int j, double& lower, double& upper) const noexcept override {
    lower = lower_[j];
    upper = upper_[j];
  }
  bool configure() override {
    state_ = hal::ArmState::kInactive;
    return true;
  }
  bool activate() override {
    if (state_ == hal::ArmState::kUnconfigured) {
      why_ = "activate before configure";
      return false;
    }
    // Targets start at the present positions: activation never moves the arm.
    for (int j = 0; j < kCount; ++j)
      robot_.controls_[first_ + j] = robot_.positions_[first_ + j];
    state_ = hal::ArmState::kActive;
    return true;
  }
  bool deactivate() override {
    state_ = hal::ArmState::kInactive;
    return true;
  }
  hal::ArmState state() const noexcept override { return state_; }
  std::string_view why() const noexcept override { return why_; }

  hal::IoStatus read(hal::JointState& out) noexcept override {
    if (state_ == hal::ArmState::kUnconfigured) return out.status = hal::IoStatus::kNotReady;
    out.count = kCount;
    for (int j = 0; j < kCount; ++j) {
      out.position[j] = robot_.positions_[first_ + j];
      out.velocity[j] = robot_.velocities_[first_ + j];
      out.effort[j] = 0;
    }
    out.stamp_ns = robot_.now_ns_;
    return out.status = hal::IoStatus::kOk;
  }
  hal::IoStatus write(std::span<const double> targets) noexcept override {
    if (state_ != hal::ArmState::kActive) return hal::IoStatus::kNotReady;
    if (static_cast<int>(targets.size()) != kCount) return hal::IoStatus::kFault;
    for (int j = 0; j < kCount; ++j)
      robot_.controls_[first_ + j] = targets[j];
    return hal::IoStatus::kOk;
  }

 private:
  static constexpr int kCount = protocol::kDescribedJoints;
  SimRobot& robot_;
  const protocol::ArmDescription& arm_;
  int first_;
  std::array<double, 7> lower_{}, upper_{};
  hal::ArmState state_ = hal::ArmState::kUnconfigured;
  std::string why_;
};

class SimRobot::CameraImpl final : public hal::Camera {
 public:
  CameraImpl(std::string name, int id, int w, int h)
      : name_(std::move(name)), id_(id), w_(w), h_(h), rgb_(3u * w * h) {}
  int id() const noexcept { return id_; }
  std::string_view name() const noexcept override { return name_; }
  int width() const noexcept override { return w_; }
  int height() const noexcept override { return h_; }
  hal::IoStatus latest(hal::FrameView& out) noexcept override {
    out = {rgb_.data(), w_, h_, stamp_, sequence_};
    if (sequence_ == delivered_) return hal::IoStatus::kStale;
    delivered_ = sequence_;
    return hal::IoStatus::kOk;
  }
  std::vector<std::uint8_t>& buffer() noexcept { return rgb_; }
  void published(std::int64_t stamp, std::uint64_t seq) noexcept {
    stamp_ = stamp;
    sequence_ = seq;
  }

 private:
  std::string name_;
  int id_, w_, h_;
  std::vector<std::uint8_t> rgb_;
  std::int64_t stamp_ = 0;
  std::uint64_t sequence_ = 0, delivered_ = 0;
};

class SimRobot::ClockImpl final : public hal::Clock {
 public:
  explicit ClockImpl(SimRobot& r) : robot_(r) {}
  std::int64_t now_ns() const noexcept override { return robot_.now_ns_; }
  hal::WaitResult sleep_until(std::int64_t deadline_ns) noexcept override {
    if (robot_.now_ns_ >= deadline_ns) return hal::WaitResult::kLate;
    while (robot_.now_ns_ < deadline_ns)
      if (!robot_.step_and_render()) return hal::WaitResult::kFailed;
    return hal::WaitResult::kOnTime;
  }
  bool simulated() const noexcept override { return true; }
  std::string_view why() const noexcept override { return robot_.last_error(); }

 private:
  SimRobot& robot_;
};

SimRobot::SimRobot(const SimRobotOptions& o) : world_(o.task, o.world) {
  if (o.period_s > 0) world_.set_control_period(o.period_s);
  world_.reset(o.seed);
  const std::size_t n = world_.joint_count();
  controls_.assign(n, 0.0);
  positions_.assign(n, 0.0);
  velocities_.assign(n, 0.0);
  world_.joint_positions(positions_);
  world_.joint_velocities(velocities_);
  controls_ = positions_;
  for (const protocol::ArmDescription& s : protocol::simulated_arms()) {
    // The 2-arm scene has no AV arm.
    if (s.first_control + protocol::kDescribedJoints > static_cast<int>(n)) continue;
    arm_impls_.push_back(std::make_unique<ArmImpl>(*this, s));
    arm_ptrs_.push_back(arm_impls_.back().get());
  }
  if (o.render) {
    renderer_ = std::make_unique<Renderer>(world_.model(), o.width, o.height, o.gl);
    for (const auto& c : world_.camera_names()) {
      const int id = mj_name2id(world_.model(), mjOBJ_CAMERA, c.c_str());
      camera_impls_.push_back(std::make_unique<CameraImpl>(c, id, o.width, o.height));
      camera_ptrs_.push_back(camera_impls_.back().get());
    }
  }
  clock_ = std::make_unique<ClockImpl>(*this);
  // The frames of tick 0: what the start looks like.
  if (renderer_) {
    ++frame_sequence_;
    for (auto& c : camera_impls_) {
      renderer_->render(world_.data(), c->id(), c->buffer());
      c->published(now_ns_, frame_sequence_);
    }
  }
}

SimRobot::~SimRobot() = default;

hal::Clock& SimRobot::clock() noexcept {
  return *clock_;
}

GlBackend SimRobot::gl_backend() const noexcept {
  return renderer_ ? renderer_->backend() : GlBackend::kAuto;
}

bool SimRobot::step_and_render() noexcept {
  const hal::MonotonicClock wall;
  const std::int64_t t0 = wall.now_ns();
  if (world_.set_controls(controls_) != StepStatus::kOk) return false;
  if (world_.step() != StepStatus::kOk) return false;
  const std::int64_t t1 = wall.now_ns();
  physics_ns_ += t1 - t0;
  ++steps_;
  now_ns_ += static_cast<std::int64_t>(std::llround(world_.control_period() * 1e9));
  world_.joint_positions(positions_);
  world_.joint_velocities(velocities_);
  if (renderer_) {
    ++frame_sequence_;
    // A renderer's error (GL, MuJoCo's) ends the run as the clock's failure with its reason,
    // never the process.
    try {
      if (steps_ == render_fault_at_) throw SimError("injected render fault");
      for (auto& c : camera_impls_) {
        renderer_->render(world_.data(), c->id(), c->buffer());
        c->published(now_ns_, frame_sequence_);
      }
    } catch (const std::exception& e) {
      render_error_ = std::string("rendering the cameras failed at step ") +
                      std::to_string(steps_) + ": " + e.what();
      return false;
    } catch (...) {
      render_error_ = "rendering the cameras failed at step " + std::to_string(steps_);
      return false;
    }
    render_ns_ += wall.now_ns() - t1;
  }
  return true;
}

}  // namespace avaloha::sim
