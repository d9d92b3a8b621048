// Lockstep physics: the MuJoCo world behind the servo chains (see physics.hpp).
#include "fwsim/physics.hpp"

#include <cmath>
#include <cstdio>

#include <stdexcept>

#include "protocol/control_table.hpp"
#include "protocol/packet.hpp"
#include "protocol/robot_description.hpp"
#include "sim/world.hpp"

namespace avaloha::fwsim {

namespace p = avaloha::protocol;

struct PhysicsCoupler::Binding {
  std::string arm;
  Chain* chain;
  std::mutex* chain_mutex;
  int first;  // the arm's first index in the world's control order
  hal::JointMap map;
  std::vector<std::vector<Servo*>> servos;  // per joint: the master, then its shadows
  std::uint64_t writes = 0;
};

PhysicsCoupler::PhysicsCoupler(const std::string& task, std::uint64_t seed, double period_s) {
  world_ = std::make_unique<sim::World>(task);
  try {
    world_->set_control_period(period_s);
  } catch (const sim::PeriodError& e) {
    throw std::invalid_argument(std::string(e.what()) +
                                ", or servos without physics for a real-time loop at any rate");
  }
  world_->reset(seed);
  const std::size_t n = world_->joint_count();
  controls_.assign(n, 0.0);
  positions_.assign(n, 0.0);
  velocities_.assign(n, 0.0);
  world_->joint_positions(positions_);
  controls_ = positions_;
}

PhysicsCoupler::~PhysicsCoupler() = default;

int PhysicsCoupler::bind(const std::string& arm, Chain& chain, std::mutex& chain_mutex,
                         const hal::ArmCalibration& calibration) {
  const protocol::ArmDescription* d = protocol::find_arm(arm);
  if (d == nullptr || d->first_control < 0)
    throw std::invalid_argument("physics arm '" + arm + "': expected left, right or middle");
  const int first = d->first_control;
  const std::string want(d->layout);
  if (chain.layout().name != want)
    throw std::invalid_argument("physics arm '" + arm + "' needs a " + want + " chain, not " +
                                std::string(chain.layout().name));
  auto b = std::make_unique<Binding>(
      Binding{arm, &chain, &chain_mutex, first, hal::JointMap(calibration), {}, 0});
  for (int j = 0; j < b->map.size(); ++j) {
    std::vector<Servo*> group{chain.find(b->map.id(j))};
    for (const auto& s : chain.layout().servos)
      if (!s.commanded && s.secondary_id == b->map.id(j)) group.push_back(chain.find(s.id));
    for (Servo* s : group) {
      if (s == nullptr)
        throw std::invalid_argument("physics arm '" + arm + "': a servo of the layout is missing");
      s->drive_externally(true);
    }
    b->servos.push_back(std::move(group));
  }
  bindings_.push_back(std::move(b));
  return static_cast<int>(bindings_.size()) - 1;
}

void PhysicsCoupler::start() {
  std::lock_guard<std::mutex> lock(mutex_);
  place_shafts_locked();
}

void PhysicsCoupler::place_shafts_locked() {
  stats_.stage = world_->stage();
  world_->joint_positions(positions_);
  world_->joint_velocities(velocities_);
  for (auto& b : bindings_) {
    std::lock_guard<std::mutex> chain_lock(*b->chain_mutex);
    for (int j = 0; j < b->map.size(); ++j) {
      const double q = positions_[b->first + j], v = velocities_[b->first + j];
      for (Servo* s : b->servos[j])
        s->set_shaft(b->map.to_ticks_exact(j, q), b->map.velocity_to_ticks(j, v));
    }
  }
}

bool PhysicsCoupler::reads(const p::PacketView& pk) noexcept {
  switch (static_cast<p::Instruction>(pk.instruction)) {
    case p::Instruction::kRead:
    case p::Instruction::kSyncRead:
    case p::Instruction::kFastSyncRead:
    case p::Instruction::kBulkRead:
    case p::Instruction::kFastBulkRead:
      return true;
    default:
      return false;
  }
}

void PhysicsCoupler::after_packet(int binding, const p::PacketView& pk) {
  if (pk.instruction != static_cast<std::uint8_t>(p::Instruction::kSyncWrite) ||
      pk.params.size() < 4)
    return;
  const unsigned address = pk.params[0] | (pk.params[1] << 8);
  const unsigned length = pk.params[2] | (pk.params[3] << 8);
  if (address > p::reg::kGoalPosition || address + length < p::reg::kGoalPosition + 4u) return;
  std::lock_guard<std::mutex> lock(mutex_);
  ++bindings_[binding]->writes;
  for (const auto& b : bindings_)
    if (b->writes <= stats_.steps) return;  // another bus has not written this tick yet
  step_locked();
  stepped_.notify_all();
}

bool PhysicsCoupler::before_read(int binding, std::chrono::milliseconds bound) {
  std::unique_lock<std::mutex> lock(mutex_);
  const bool ok =
      stepped_.wait_for(lock, bound, [&] { return stats_.steps >= bindings_[binding]->writes; });
  if (!ok) ++stats_.read_waits_missed;
  return ok;
}

void PhysicsCoupler::step_locked() {
  for (auto& b : bindings_) {
    std::lock_guard<std::mutex> chain_lock(*b->chain_mutex);
    for (int j = 0; j < b->map.size(); ++j) {
      const Servo* s = b->servos[j].front();
      // A servo with torque off would sag; holding where it is keeps the world well-posed.
      const std::int32_t goal = s->torque_on() ? s->goal_position() : s->reported_position();
      controls_[b->first + j] = b->map.to_joint(j, goal);
    }
  }
  ++stats_.steps;  // a tick is consumed even if the world refuses it: reads must not hang
  if (world_->set_controls(controls_) != sim::StepStatus::kOk ||
      world_->step() != sim::StepStatus::kOk) {
    ++stats_.step_failures;
    error_ = world_->last_error();
    return;
  }
  place_shafts_locked();
}

PhysicsStats PhysicsCoupler::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

double PhysicsCoupler::control_period() const noexcept {
  return world_->control_period();
}

std::string PhysicsCoupler::last_error() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return error_;
}

}  // namespace avaloha::fwsim
