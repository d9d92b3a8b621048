// Lockstep physics for firmware-sim: servo chains whose shafts the MuJoCo world moves. The world
// steps once every bound bus has had its Goal Position sync write for the tick, and a read
// waits (bounded) for that step, so the host's real bus driver runs a deterministic loop.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "fwsim/chain.hpp"
#include "hal/dxl_arm.hpp"
#include "protocol/parser.hpp"

namespace avaloha::sim {
class World;
}

namespace avaloha::fwsim {

struct PhysicsStats {
  std::uint64_t steps = 0;
  std::uint64_t read_waits_missed = 0;  // a read gave up waiting for its tick's step
  std::uint64_t step_failures = 0;      // the world refused a step (diverged, bad control)
  int stage = 0;                        // the task's success stage after the last step
};

class PhysicsCoupler {
 public:
  // Throws std::invalid_argument / sim::SimError with a message naming the task. Each tick
  // steps `period_s` of the world (the host loop's period): a whole number of the model's
  // physics steps, or std::invalid_argument.
  PhysicsCoupler(const std::string& task, std::uint64_t seed, double period_s = 0.04);
  ~PhysicsCoupler();
  PhysicsCoupler(const PhysicsCoupler&) = delete;
  PhysicsCoupler& operator=(const PhysicsCoupler&) = delete;

  // Binds a chain to an arm of the world (left, right, middle); returns the binding index.
  // Every servo of the chain's layout becomes physics-driven; shadows follow their masters.
  int bind(const std::string& arm, Chain& chain, std::mutex& chain_mutex,
           const hal::ArmCalibration& calibration);
  // Puts every bound shaft where the world's reset put the joints.
  void start();

  // Call after the chain handled `packet` (without holding the chain's mutex): a sync write
  // that covers Goal Position counts as the bus's write for the tick.
  void after_packet(int binding, const protocol::PacketView& packet);
  // Call before the chain handles a packet that reads: waits until this bus's last write has
  // been stepped. False when the bound passed (the reply then shows the old state).
  bool before_read(int binding, std::chrono::milliseconds bound);
  static bool reads(const protocol::PacketView& packet) noexcept;

  PhysicsStats stats() const;
  double control_period() const noexcept;
  std::string last_error() const;

 private:
  struct Binding;
  void step_locked();
  // Every bound shaft (shadows too) where the world's joints are; the stage the world is at.
  void place_shafts_locked();

  std::unique_ptr<sim::World> world_;
  std::vector<std::unique_ptr<Binding>> bindings_;
  std::vector<double> controls_, positions_, velocities_;
  mutable std::mutex mutex_;
  std::condition_variable stepped_;
  PhysicsStats stats_;
  std::string error_;
};

}  // namespace avaloha::fwsim
