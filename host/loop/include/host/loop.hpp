// The deterministic host loop: every tick reads all arms and cameras, runs the active controller,
// applies the safety guard, writes all arms and hands the tick to a sink; timed against absolute
// deadlines on the hal::Clock it is given (lockstep in simulation). Sees hal/ interfaces only.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "hal/robot.hpp"
#include "host/bus_workers.hpp"
#include "host/timing.hpp"

namespace avaloha::host {

inline constexpr int kMaxArms = 5;  // two followers, the AV arm, two leaders
inline constexpr int kMaxJoints = kMaxArms * hal::kMaxArmJoints;

struct TickInput {
  std::int64_t tick = 0;
  std::int64_t now_ns = 0;
  std::span<const hal::JointState> arms;
  std::span<const hal::FrameView> frames;
  // What each arm holds now: the loop's last targets after the guard (a controller that anchors
  // on the commanded pose, not the sagging measured one, reads them).
  std::span<const std::array<double, hal::kMaxArmJoints>> targets;
};

// A Cartesian goal for one arm, turned into joints by the loop's CartesianSolver (the IK stage).
struct CartesianTarget {
  enum class Kind : std::uint8_t { kNone, kPose, kLookAt };
  Kind kind = Kind::kNone;
  std::array<double, 3> position{};                 // kPose: the end effector's position, m
  std::array<double, 4> orientation{1.0, 0, 0, 0};  // kPose: unit quaternion w, x, y, z
  std::array<double, 3> point{};                    // kLookAt: the point the camera watches
  double distance = 0.3;                            // kLookAt: from this far, m
  double gripper = -1.0;                            // 0 closed .. 1 open; < 0 keeps the last
};

// Joint targets per arm; an arm without `valid` holds its last target this tick, unless it has a
// Cartesian target, which the IK stage solves into joints.
struct Command {
  std::array<std::array<double, hal::kMaxArmJoints>, kMaxArms> q{};
  std::array<bool, kMaxArms> valid{};
  std::array<CartesianTarget, kMaxArms> cartesian{};
  // When the input this command answers arrived, on the loop's clock (a teleop message); -1:
  // none. The loop times it to the write (Stage::kInputWait, kInputToWrite).
  std::int64_t input_ns = -1;
  // A takeover this tick (shared control): when the input that engaged the operator arrived, on
  // the loop's clock; -1: none. Timed to the write (Stage::kEngageToWrite).
  std::int64_t engage_ns = -1;
  // Per arm: 1 where an operator (or DAgger's demonstrator) commanded it this tick, not the
  // session's driving controller; reaches TickRecord and LCM's joint command.
  std::array<std::uint8_t, kMaxArms> operated{};
};

// The IK stage's solver, chosen by main() (host::KinSolver wraps avaloha::kin). Bounded, no
// allocation; false when it has no answer this tick (the arm then holds).
class CartesianSolver {
 public:
  virtual ~CartesianSolver() = default;
  virtual bool solve(int arm, const hal::JointState& state, std::span<const double> last_target,
                     const CartesianTarget& target, std::span<double> q_out) noexcept = 0;
};

class Controller {
 public:
  virtual ~Controller() = default;
  virtual const char* name() const noexcept = 0;
  // Called once, after activation, with the first state (not in the tick).
  virtual void start(const TickInput& first) { (void)first; }
  // false: nothing new this tick (the watchdog counts it). Never throws, never allocates.
  virtual bool decide(const TickInput& in, Command& out) noexcept = 0;
  virtual bool finished() const noexcept { return false; }
  // The arms come back to this controller after someone else drove them (shared control: the
  // operator handed back): drop what was planned from older states and go on from `now`'s.
  // Called on the loop thread before that tick's decide(); bounded, never throws.
  virtual void resume(const TickInput& now) noexcept { (void)now; }
};

// Everything of one tick that a recorder or telemetry wants, flattened over the arms in order.
struct TickRecord {
  std::int64_t tick = 0, now_ns = 0;
  int joints = 0, arms = 0;
  std::array<double, kMaxJoints> position{}, velocity{}, command{};
  std::array<hal::IoStatus, kMaxArms> read_status{};
  std::array<std::uint8_t, kMaxArms> operated{};  // Command::operated
  // This tick's stages so far (read, cameras, decide, ik, safety, write), ns, monotonic clock.
  // With parallel buses, read and write are the whole stage (the slowest bus), not a sum.
  std::array<std::int64_t, 6> stage_ns{};
  std::int64_t overruns = 0, skipped_ticks = 0, stale_reads = 0;
  std::span<const hal::FrameView> frames;
};
class TickSink {
 public:
  virtual ~TickSink() = default;
  virtual void on_tick(const TickRecord& r) noexcept = 0;  // must not block
  // True once the sink takes no more ticks (an episode whose disk filled); the loop stops on it
  // where LoopConfig::stop_on_sink_failure says so.
  virtual bool failed() const noexcept { return false; }
};

// Hands each tick to several sinks in order (null entries are skipped).
class TeeSink final : public TickSink {
 public:
  explicit TeeSink(std::vector<TickSink*> sinks) : sinks_(std::move(sinks)) {}
  void on_tick(const TickRecord& r) noexcept override {
    for (TickSink* s : sinks_)
      if (s) s->on_tick(r);
  }
  bool failed() const noexcept override {
    return std::any_of(sinks_.begin(), sinks_.end(),
                       [](const TickSink* s) { return s && s->failed(); });
  }

 private:
  std::vector<TickSink*> sinks_;
};

// One joint's safety envelope: where it may be commanded and how fast the command may move.
// The guard intersects the position range with the arm's own limits (hal::Arm::limits: the
// model's, or the servos' limit registers after calibration); velocity and acceleration bound
// every target it lets through, from the measured position at activation on (so nothing jumps
// at start, whatever the controller asks).
struct JointEnvelope {
  double lower = -1e9, upper = 1e9;              // rad (gripper: normalised 0..1)
  double max_velocity = 3.14159265358979323846;  // rad/s (or per second)
  double max_acceleration = 20.0;                // rad/s^2
};
using ArmEnvelope = std::array<JointEnvelope, hal::kMaxArmJoints>;

struct LoopConfig {
  std::int64_t period_ns = 40'000'000;  // 25 Hz, the simulation's control period
  std::int64_t max_ticks = 0;           // 0: until the controller finishes or a stop
  // Arms on ports of their own (hal::Arm::io_channel) exchange their buses at the same time, one
  // worker thread per bus, so the tick's bus stage costs the slowest bus, not the sum; false:
  // one after another on the loop thread (the old way, kept to compare against).
  bool parallel_buses = true;
  // On a real clock, a bus whose read is not in this long after the tick began is that arm's
  // stale read this tick (and its write waits until the exchange ends), so one slow bus does not
  // hold the other arms' writes past their deadline. 0: 70 % of the period. On a simulated clock
  // (lockstep) the exchange is waited for, up to a bound of 10 s.
  std::int64_t read_budget_ns = 0;
  // Per arm, in the loop's arm order; the defaults above where the app sets none.
  std::array<ArmEnvelope, kMaxArms> envelope{};
  double max_step = 0.25;             // rad (or normalised gripper) per tick, on top
  int watchdog_ticks = 5;             // ticks without a command before it says so
  int max_stale_ticks = 10;           // consecutive reads without fresh data before a safe stop
  int black_box_ticks = 250;          // the last ticks kept for the black box
  bool stop_on_sink_failure = false;  // a sink that failed (recording) stops the run
};

// One tick as the black box keeps it: what was read, what was commanded, how long it took.
struct BlackBoxEntry {
  std::int64_t tick = 0, now_ns = 0, work_ns = 0;
  int joints = 0;
  std::array<double, kMaxJoints> position{}, command{};
  std::array<hal::IoStatus, kMaxArms> read_status{};
};

enum class StopReason : std::uint8_t {
  kTicksDone,
  kControllerFinished,
  kStopRequested,  // Ctrl-C: the tick in flight finished
  kArmFault,       // an arm reported a fault or went stale too long; all arms deactivated
  kClockFailed,    // the clock could not advance (simulation step failed)
  kStartFailed,    // configure / activate failed (see why())
  kSinkFailed,  // a sink stopped taking ticks (the episode's disk filled) and the config says stop
};
const char* stop_reason_name(StopReason r) noexcept;

struct SafetyCounters {
  std::int64_t non_finite_commands = 0;  // commands with NaN / inf, replaced by holding
  std::int64_t limit_clips = 0;          // targets clipped into the joint range
  std::int64_t step_clips = 0;           // targets limited to max_step from the last one
  std::int64_t envelope_clips = 0;       // targets held back to the envelope's speed or accel.
  std::int64_t watchdog_holds = 0;       // ticks held because the controller went quiet
  std::int64_t stale_reads = 0;          // arm reads without fresh data
  std::int64_t stale_frames = 0;         // cameras without a new frame for the tick
  std::int64_t ik_solves = 0;            // Cartesian targets solved into joints
  std::int64_t ik_failures = 0;          // ... that had no answer (or no solver): held
  // Parallel buses: exchanges not done by their join's deadline (the read counted stale, or a
  // write that had to wait for the bus's last exchange to end).
  std::int64_t late_exchanges = 0;
};

class Loop {
 public:
  Loop(const LoopConfig& config, std::span<hal::Arm* const> arms,
       std::span<hal::Camera* const> cameras, hal::Clock& clock, Controller& controller,
       TickSink* sink = nullptr);

  // Configures and activates every arm, runs ticks, deactivates every arm (also on error).
  StopReason run(const std::atomic<bool>* stop = nullptr);

  const LoopTiming& timing() const noexcept { return timing_; }
  const SafetyCounters& safety() const noexcept { return safety_; }
  const std::string& why() const noexcept { return why_; }
  // The IK stage for controllers that give Cartesian targets (call before run()).
  void set_cartesian_solver(CartesianSolver* solver) noexcept { solver_ = solver; }
  std::int64_t ticks() const noexcept { return timing_.ticks; }
  // Arms that had a bus thread of their own in the last run (parallel buses); 0: all serial.
  int bus_workers() const noexcept { return bus_workers_; }
  // The last black_box_ticks ticks, oldest first (a copy: call it after run()).
  std::vector<BlackBoxEntry> black_box() const;

 private:
  bool tick(std::int64_t index) noexcept;
  bool start_workers() noexcept;
  void read_arms() noexcept;
  bool write_arms(std::int64_t index, std::int64_t t0) noexcept;
  bool check_reads(std::int64_t index, std::int64_t t0) noexcept;
  BusWorkers::TimePoint join_deadline(std::int64_t budget_ns) const noexcept;
  void guard(const Command& proposed) noexcept;
  void note_black_box(std::int64_t index, std::int64_t t0) noexcept;

  LoopConfig config_;
  std::span<hal::Arm* const> arms_;
  std::span<hal::Camera* const> cameras_;
  hal::Clock& clock_;
  Controller& controller_;
  TickSink* sink_;
  CartesianSolver* solver_ = nullptr;
  std::array<hal::JointState, kMaxArms> state_{};
  std::array<hal::FrameView, 8> frames_{};
  std::array<std::array<double, hal::kMaxArmJoints>, kMaxArms> lower_{}, upper_{}, target_{};
  // The velocity of the guarded targets (what the envelope's acceleration limit acts on).
  std::array<std::array<double, hal::kMaxArmJoints>, kMaxArms> target_velocity_{};
  std::array<std::array<double, hal::kMaxArmJoints>, kMaxArms> goal_{};  // the last goal given
  Command command_{};
  TickRecord record_{};
  int quiet_ticks_ = 0;
  std::array<int, kMaxArms> stale_ticks_{};
  std::array<hal::IoStatus, kMaxArms> read_status_{};
  // Parallel buses: worker slot of each arm (-1: exchanged on the loop thread), and the arm of
  // each slot; posted_: the slot's exchange started this tick.
  BusWorkers workers_;
  std::array<int, kMaxArms> worker_of_{};
  std::array<int, kMaxArms> arm_of_worker_{};
  std::array<bool, kMaxArms> posted_{};
  BusWorkers::TimePoint tick_start_{};
  int bus_workers_ = 0;
  std::vector<BlackBoxEntry> black_box_;  // ring, sized once
  std::size_t black_box_next_ = 0, black_box_count_ = 0;
  LoopTiming timing_{};
  SafetyCounters safety_{};
  StopReason stop_ = StopReason::kTicksDone;
  std::string why_;
};

}  // namespace avaloha::host
