// The host loop: read, decide, guard, write, record, wait; timed, bounded, allocation-free.
#include "host/loop.hpp"

#include <algorithm>
#include <cmath>

namespace avaloha::host {

const char* stop_reason_name(StopReason r) noexcept {
  switch (r) {
    case StopReason::kTicksDone:
      return "ticks done";
    case StopReason::kControllerFinished:
      return "controller finished";
    case StopReason::kStopRequested:
      return "stop requested";
    case StopReason::kArmFault:
      return "arm fault";
    case StopReason::kClockFailed:
      return "clock failed";
    case StopReason::kStartFailed:
      return "start failed";
    case StopReason::kSinkFailed:
      return "recording failed";
  }
  return "?";
}

namespace {
// Stage durations are measured on the monotonic clock whatever the loop runs on: they are
// instruments, never inputs, so the simulated loop stays deterministic.
std::int64_t wall_ns() noexcept {
  static const hal::MonotonicClock clock;
  return clock.now_ns();
}
}  // namespace

Loop::Loop(const LoopConfig& config, std::span<hal::Arm* const> arms,
           std::span<hal::Camera* const> cameras, hal::Clock& clock, Controller& controller,
           TickSink* sink)
    : config_(config),
      arms_(arms),
      cameras_(cameras),
      clock_(clock),
      controller_(controller),
      sink_(sink) {
  black_box_.resize(static_cast<std::size_t>(std::max(1, config.black_box_ticks)));
}

std::vector<BlackBoxEntry> Loop::black_box() const {
  std::vector<BlackBoxEntry> out;
  const std::size_t n = black_box_.size();
  for (std::size_t i = 0; i < black_box_count_; ++i)
    out.push_back(black_box_[(black_box_next_ + n - black_box_count_ + i) % n]);
  return out;
}

StopReason Loop::run(const std::atomic<bool>* stop) {
  if (arms_.size() > kMaxArms || cameras_.size() > frames_.size() || config_.period_ns <= 0) {
    why_ = "the loop takes at most " + std::to_string(kMaxArms) + " arms and " +
           std::to_string(frames_.size()) + " cameras, and a period > 0";
    return StopReason::kStartFailed;
  }
  std::size_t active = 0;
  auto deactivate_all = [&] {
    workers_.stop();  // no exchange in flight on a port being closed
    for (std::size_t a = 0; a < active; ++a)
      arms_[a]->deactivate();
  };
  for (hal::Arm* arm : arms_) {
    if (arm->joint_count() > hal::kMaxArmJoints || !arm->configure() || !arm->activate()) {
      why_ = "arm " + std::string(arm->name()) + ": " + std::string(arm->why());
      deactivate_all();
      return StopReason::kStartFailed;
    }
    ++active;
  }
  int joints = 0;
  for (std::size_t a = 0; a < arms_.size(); ++a) {
    for (int j = 0; j < arms_[a]->joint_count(); ++j) {
      arms_[a]->limits(j, lower_[a][j], upper_[a][j]);
      const JointEnvelope& e = config_.envelope[a][static_cast<std::size_t>(j)];
      lower_[a][j] = std::max(lower_[a][j], e.lower);
      upper_[a][j] = std::min(upper_[a][j], e.upper);
      if (!(lower_[a][j] <= upper_[a][j]) || !(e.max_velocity > 0) || !(e.max_acceleration > 0)) {
        why_ = "arm " + std::string(arms_[a]->name()) + " joint " +
               std::string(arms_[a]->joint_name(j)) +
               ": the safety envelope leaves no range or speed (check the calibration's limits)";
        deactivate_all();
        return StopReason::kStartFailed;
      }
    }
    if (arms_[a]->read(state_[a]) == hal::IoStatus::kFault) {
      why_ = "arm " + std::string(arms_[a]->name()) + " reports a fault at start";
      deactivate_all();
      return StopReason::kStartFailed;
    }
    target_[a] = state_[a].position;  // hold where it is, at rest: the envelope ramps from here
    target_velocity_[a] = {};
    goal_[a] = state_[a].position;
    joints += arms_[a]->joint_count();
  }
  record_.joints = joints;
  if (!start_workers()) {
    deactivate_all();
    return StopReason::kStartFailed;
  }
  TickInput first{0, clock_.now_ns(), std::span(state_.data(), arms_.size()),
                  std::span(frames_.data(), cameras_.size()),
                  std::span(target_.data(), arms_.size())};
  try {
    controller_.start(first);
  } catch (const std::exception& e) {
    why_ = std::string("controller ") + controller_.name() + ": " + e.what();
    deactivate_all();
    return StopReason::kStartFailed;
  }

  stop_ = StopReason::kTicksDone;
  std::int64_t deadline = clock_.now_ns() + config_.period_ns;
  std::int64_t last_start = -1;
  for (std::int64_t i = 0; config_.max_ticks == 0 || i < config_.max_ticks; ++i) {
    if (stop && stop->load(std::memory_order_relaxed)) {
      stop_ = StopReason::kStopRequested;
      break;
    }
    if (config_.stop_on_sink_failure && sink_ && sink_->failed()) {
      stop_ = StopReason::kSinkFailed;
      why_ = "the recorder stopped taking ticks";
      break;
    }
    const std::int64_t start = wall_ns();
    if (last_start >= 0) {
      const std::int64_t interval = start - last_start;
      timing_[Stage::kInterval].add(interval);
      if (!clock_.simulated())
        timing_[Stage::kJitter].add(std::llabs(interval - config_.period_ns));
    }
    last_start = start;
    if (!tick(i)) break;
    ++timing_.ticks;
    if (controller_.finished()) {
      stop_ = StopReason::kControllerFinished;
      break;
    }
    const std::int64_t w0 = wall_ns();
    const hal::WaitResult r = clock_.sleep_until(deadline);
    timing_[Stage::kWait].add(wall_ns() - w0);
    if (r == hal::WaitResult::kFailed) {
      stop_ = StopReason::kClockFailed;
      why_ = "the clock could not advance to tick " + std::to_string(i + 1);
      if (const std::string_view w = clock_.why(); !w.empty()) why_ += ": " + std::string(w);
      break;
    }
    if (r == hal::WaitResult::kLate) {
      // Late: count it, drop the periods already gone, and keep the grid (never burst).
      ++timing_.overruns;
      const std::int64_t now = clock_.now_ns();
      const std::int64_t missed = (now - deadline) / config_.period_ns + 1;
      timing_.skipped_ticks += missed - 1;
      deadline += missed * config_.period_ns;
      if (clock_.sleep_until(deadline) == hal::WaitResult::kFailed) {
        stop_ = StopReason::kClockFailed;
        why_ = "the clock could not advance after an overrun";
        break;
      }
    }
    deadline += config_.period_ns;
  }
  deactivate_all();
  return stop_;
}

BusWorkers::TimePoint Loop::join_deadline(std::int64_t budget_ns) const noexcept {
  // Lockstep: the far side answers when the world has stepped, however long that takes on this
  // machine; a real clock gives each join its share of the period.
  constexpr std::int64_t kLockstepBoundNs = 10'000'000'000;
  return tick_start_ + std::chrono::nanoseconds(clock_.simulated() ? kLockstepBoundNs : budget_ns);
}

void Loop::read_arms() noexcept {
  tick_start_ = std::chrono::steady_clock::now();
  for (int w = 0; w < workers_.size(); ++w)
    posted_[w] = workers_.post_read(w);
  for (std::size_t a = 0; a < arms_.size(); ++a)
    if (worker_of_[a] < 0) read_status_[a] = arms_[a]->read(state_[a]);
  const std::int64_t budget =
      config_.read_budget_ns > 0 ? config_.read_budget_ns : config_.period_ns * 7 / 10;
  const BusWorkers::TimePoint until = join_deadline(budget);
  for (int w = 0; w < workers_.size(); ++w) {
    const int a = arm_of_worker_[w];
    hal::IoStatus s = hal::IoStatus::kStale;
    if (posted_[w] && workers_.join(w, until, s)) {
      state_[a] = workers_.state(w);
    } else {
      // Late: the arm keeps its last state and counts stale, as a read that timed out does.
      ++safety_.late_exchanges;
      s = hal::IoStatus::kStale;
    }
    read_status_[a] = s;
  }
}

bool Loop::check_reads(std::int64_t index, std::int64_t t0) noexcept {
  for (std::size_t a = 0; a < arms_.size(); ++a) {
    const hal::IoStatus s = read_status_[a];
    if (s == hal::IoStatus::kStale) {
      ++safety_.stale_reads;
      if (++stale_ticks_[a] > config_.max_stale_ticks) {
        stop_ = StopReason::kArmFault;
        why_ = "tick " + std::to_string(index) + ": arm " + std::string(arms_[a]->name()) +
               ": no fresh joint state for " + std::to_string(stale_ticks_[a]) +
               " ticks (a servo or the link stopped answering)";
        note_black_box(index, t0);
        return false;
      }
    } else {
      stale_ticks_[a] = 0;
    }
    if (s == hal::IoStatus::kFault || s == hal::IoStatus::kNotReady) {
      stop_ = StopReason::kArmFault;
      why_ = "tick " + std::to_string(index) + ": arm " + std::string(arms_[a]->name()) + " read " +
             hal::io_status_name(s) + ": " + std::string(arms_[a]->why());
      note_black_box(index, t0);
      return false;
    }
  }
  return true;
}

bool Loop::write_arms(std::int64_t index, std::int64_t t0) noexcept {
  for (int w = 0; w < workers_.size(); ++w) {
    const int a = arm_of_worker_[w];
    posted_[w] =
        workers_.post_write(w, std::span<const double>(target_[a].data(), arms_[a]->joint_count()));
    // Still busy with a read that overran: this tick's target goes with the next write.
    if (!posted_[w]) ++safety_.late_exchanges;
  }
  auto failed = [&](std::size_t a, hal::IoStatus s) {
    if (s != hal::IoStatus::kFault && s != hal::IoStatus::kNotReady) return false;
    stop_ = StopReason::kArmFault;
    why_ = "tick " + std::to_string(index) + ": arm " + std::string(arms_[a]->name()) + " write " +
           hal::io_status_name(s) + ": " + std::string(arms_[a]->why());
    note_black_box(index, t0);
    return true;
  };
  bool ok = true;
  for (std::size_t a = 0; a < arms_.size(); ++a)
    if (worker_of_[a] < 0 && failed(a, arms_[a]->write(std::span<const double>(
                                           target_[a].data(), arms_[a]->joint_count()))))
      return false;
  const BusWorkers::TimePoint until = join_deadline(config_.period_ns);
  for (int w = 0; w < workers_.size() && ok; ++w) {
    hal::IoStatus s = hal::IoStatus::kOk;
    if (!posted_[w]) continue;
    if (!workers_.join(w, until, s))
      ++safety_.late_exchanges;  // the next tick's post finds out whether it ended
    else if (failed(static_cast<std::size_t>(arm_of_worker_[w]), s))
      ok = false;
  }
  return ok;
}

bool Loop::start_workers() noexcept {
  // An arm gets a worker when its port is its own: two arms naming one channel share a bus and
  // must take turns, so both stay on the loop thread.
  std::array<hal::Arm*, kMaxArms> mine{};
  int n = 0;
  worker_of_.fill(-1);
  for (std::size_t a = 0; config_.parallel_buses && a < arms_.size(); ++a) {
    const std::string_view ch = arms_[a]->io_channel();
    bool shared = ch.empty();
    for (std::size_t b = 0; !shared && b < arms_.size(); ++b)
      shared = b != a && arms_[b]->io_channel() == ch;
    if (shared) continue;
    worker_of_[a] = n;
    arm_of_worker_[n] = static_cast<int>(a);
    mine[n++] = arms_[a];
  }
  try {
    workers_.start(std::span<hal::Arm* const>(mine.data(), static_cast<std::size_t>(n)));
    bus_workers_ = n;
  } catch (const std::exception& e) {
    why_ = std::string("could not start the bus threads: ") + e.what();
    workers_.stop();
    return false;
  }
  return true;
}

bool Loop::tick(std::int64_t index) noexcept {
  const std::int64_t t0 = wall_ns();
  read_arms();
  if (!check_reads(index, t0)) return false;
  const std::int64_t t1 = wall_ns();
  for (std::size_t c = 0; c < cameras_.size(); ++c)
    if (cameras_[c]->latest(frames_[c]) != hal::IoStatus::kOk) ++safety_.stale_frames;
  const std::int64_t t2 = wall_ns();
  // The latch: the controller takes its inputs (a teleop message) as of now, after the bus
  // exchange and the cameras, so a message that came in while the buses were read is this
  // tick's. From here to the bus is the decide, the IK, the guard and the write.
  const TickInput in{index, clock_.now_ns(), std::span(state_.data(), arms_.size()),
                     std::span(frames_.data(), cameras_.size()),
                     std::span(target_.data(), arms_.size())};
  command_.valid.fill(false);
  command_.input_ns = command_.engage_ns = -1;
  command_.operated.fill(0);
  for (auto& c : command_.cartesian)
    c.kind = CartesianTarget::Kind::kNone;
  const bool decided = controller_.decide(in, command_);
  if (!decided) command_.valid.fill(false);
  const std::int64_t t3 = wall_ns();
  bool any_cartesian = false;
  for (std::size_t a = 0; decided && a < arms_.size(); ++a) {
    const CartesianTarget& c = command_.cartesian[a];
    if (command_.valid[a] || c.kind == CartesianTarget::Kind::kNone) continue;
    any_cartesian = true;
    const int n = arms_[a]->joint_count();
    if (solver_ && read_status_[a] == hal::IoStatus::kOk &&
        solver_->solve(static_cast<int>(a), state_[a],
                       std::span<const double>(target_[a].data(), n), c,
                       std::span<double>(command_.q[a].data(), n))) {
      command_.valid[a] = true;
      ++safety_.ik_solves;
    } else {
      ++safety_.ik_failures;
    }
  }
  // An arm whose state is stale holds: nobody should act on data that did not arrive.
  for (std::size_t a = 0; a < arms_.size(); ++a)
    if (read_status_[a] != hal::IoStatus::kOk) command_.valid[a] = false;
  const std::int64_t t3b = wall_ns();
  if (decided) {
    quiet_ticks_ = 0;
  } else if (++quiet_ticks_ > config_.watchdog_ticks) {
    ++safety_.watchdog_holds;
  }
  guard(command_);
  const std::int64_t t4 = wall_ns();
  if (any_cartesian) timing_[Stage::kIk].add(t3b - t3);
  if (!write_arms(index, t0)) return false;
  const std::int64_t t5 = wall_ns();
  if (decided && command_.input_ns >= 0 && command_.input_ns <= in.now_ns) {
    // The wait on the loop's clock, the tick's work since on the wall clock: the same clock on
    // hardware (CLOCK_MONOTONIC); in lockstep the wait is simulated time.
    const std::int64_t waited = in.now_ns - command_.input_ns;
    timing_[Stage::kInputWait].add(waited);
    timing_[Stage::kInputToWrite].add(waited + (t5 - t2));
  }
  if (decided && command_.engage_ns >= 0 && command_.engage_ns <= in.now_ns)
    timing_[Stage::kEngageToWrite].add(in.now_ns - command_.engage_ns + (t5 - t2));
  // The latch's budget: what the tick spends between taking its inputs and the bus.
  timing_[Stage::kLatchToWrite].add(t5 - t2);
  record_.tick = index;
  record_.now_ns = in.now_ns;
  int k = 0;
  for (std::size_t a = 0; a < arms_.size(); ++a) {
    for (int j = 0; j < arms_[a]->joint_count(); ++j, ++k) {
      record_.position[k] = state_[a].position[j];
      record_.velocity[k] = state_[a].velocity[j];
      record_.command[k] = target_[a][j];
    }
  }
  record_.frames = in.frames;
  record_.arms = static_cast<int>(arms_.size());
  record_.read_status = read_status_;
  record_.operated = command_.operated;
  record_.stage_ns = {t1 - t0, t2 - t1, t3 - t2, t3b - t3, t4 - t3b, t5 - t4};
  record_.overruns = timing_.overruns;
  record_.skipped_ticks = timing_.skipped_ticks;
  record_.stale_reads = safety_.stale_reads;
  if (sink_) sink_->on_tick(record_);
  const std::int64_t t6 = wall_ns();
  note_black_box(index, t0);
  timing_[Stage::kRead].add(t1 - t0);
  timing_[Stage::kCameras].add(t2 - t1);
  timing_[Stage::kDecide].add(t3 - t2);
  timing_[Stage::kSafety].add(t4 - t3b);
  timing_[Stage::kWrite].add(t5 - t4);
  timing_[Stage::kRecord].add(t6 - t5);
  timing_[Stage::kWork].add(t6 - t0);
  return true;
}

void Loop::note_black_box(std::int64_t index, std::int64_t t0) noexcept {
  BlackBoxEntry& e = black_box_[black_box_next_];
  e.tick = index;
  e.now_ns = clock_.now_ns();
  e.work_ns = wall_ns() - t0;
  int k = 0;
  for (std::size_t a = 0; a < arms_.size(); ++a) {
    e.read_status[a] = read_status_[a];
    for (int j = 0; j < arms_[a]->joint_count(); ++j, ++k) {
      e.position[k] = state_[a].position[j];
      e.command[k] = target_[a][j];
    }
  }
  e.joints = k;
  black_box_next_ = (black_box_next_ + 1) % black_box_.size();
  black_box_count_ = std::min(black_box_count_ + 1, black_box_.size());
}

void Loop::guard(const Command& proposed) noexcept {
  const double dt = static_cast<double>(config_.period_ns) * 1e-9;
  for (std::size_t a = 0; a < arms_.size(); ++a) {
    const int n = arms_[a]->joint_count();
    bool finite = proposed.valid[a];
    for (int j = 0; finite && j < n; ++j)
      finite = std::isfinite(proposed.q[a][j]);
    if (proposed.valid[a] && !finite) ++safety_.non_finite_commands;
    for (int j = 0; j < n; ++j) {
      const JointEnvelope& e = config_.envelope[a][static_cast<std::size_t>(j)];
      const double last = target_[a][j];
      double& velocity = target_velocity_[a][j];
      double& last_goal = goal_[a][j];
      if (!finite) {
        // Holds where the last target is (no input, stale data, a bad command): stopping is
        // the safe answer to not knowing, and the next command ramps up from rest.
        velocity = 0.0;
        last_goal = last;
        continue;
      }
      double goal = proposed.q[a][j];
      if (goal < lower_[a][j] || goal > upper_[a][j]) {
        goal = std::clamp(goal, lower_[a][j], upper_[a][j]);
        ++safety_.limit_clips;
      }
      // A goal the envelope allows this tick is taken exactly. Otherwise the velocity wanted is
      // the goal's own (so a moving goal is followed without lag) plus what closes the rest of
      // the gap and can still stop at it at the acceleration limit; whatever that estimate is,
      // the target's velocity stays within the limit and changes by at most a tick's
      // acceleration, so the guarantee does not depend on it. A goal that moved faster than the
      // envelope allows jumped (a takeover, a hand-back, a new plan): it is a place to arrive at
      // and stop, not a motion to match, which would carry the target past it. The goal's own
      // motion is the commanded one, before the per-tick step clip below (a clipped goal creeps
      // at max_step a tick, which is no motion of the command's).
      const double error = goal - last;
      const double exact = error / dt;
      const double moved = (goal - last_goal) / dt;
      const double goal_velocity = std::abs(moved) <= e.max_velocity ? moved : 0.0;
      const bool too_far = std::abs(error) > config_.max_step;
      double next = goal;
      // Taken exactly only where it can also go on with the goal from there next tick: arriving
      // faster than a tick's braking would carry the target past a goal that stops.
      if (too_far || std::abs(exact) > e.max_velocity ||
          std::abs(exact - velocity) > e.max_acceleration * dt ||
          std::abs(exact - goal_velocity) > e.max_acceleration * dt) {
        const double rest = error - goal_velocity * dt;
        // The fastest approach that still stops at the goal braking a tick at a time (the
        // continuous sqrt(2 a d) overshoots by up to a tick's worth of it).
        const double acc = e.max_acceleration;
        const double braking =
            acc * (std::sqrt(dt * dt / 4 + 2 * std::abs(rest) / std::max(acc, 1e-12)) - dt / 2);
        const double closing = std::copysign(std::min(braking, std::abs(rest) / dt), rest);
        const double wanted = std::clamp(goal_velocity + closing, -e.max_velocity, e.max_velocity);
        velocity +=
            std::clamp(wanted - velocity, -e.max_acceleration * dt, e.max_acceleration * dt);
        next = last + velocity * dt;
        ++safety_.envelope_clips;
      }
      if (too_far) ++safety_.step_clips;
      if (std::abs(next - last) > config_.max_step)
        next = last + std::copysign(config_.max_step, next - last);
      next = std::clamp(next, lower_[a][j], upper_[a][j]);
      velocity = (next - last) / dt;  // a limit that stopped it stopped its velocity too
      target_[a][j] = next;
      last_goal = goal;
    }
  }
}

}  // namespace avaloha::host
