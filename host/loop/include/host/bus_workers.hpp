// One thread per bus: the arms' reads and writes of a tick exchanged concurrently, posted and
// joined by the tick with no allocation and a wait bounded by a deadline the tick gives.
#pragma once

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <span>
#include <thread>

#include "hal/robot.hpp"

namespace avaloha::host {

class BusWorkers {
 public:
  static constexpr int kMaxWorkers = 5;
  using TimePoint = std::chrono::steady_clock::time_point;

  BusWorkers() = default;
  BusWorkers(const BusWorkers&) = delete;
  BusWorkers& operator=(const BusWorkers&) = delete;
  ~BusWorkers() { stop(); }

  // A thread for each arm, in slot order (before the ticks: it allocates). At most kMaxWorkers.
  void start(std::span<hal::Arm* const> arms);
  // Waits for every exchange still running (each bounded by its arm's own timeouts), then ends
  // the threads. Safe to call twice.
  void stop() noexcept;
  int size() const noexcept { return count_; }

  // Starts slot i's read into its own state (state(i)); false when the slot is still busy with
  // an exchange that overran an earlier join (nothing is started: the arm is late).
  bool post_read(int i) noexcept;
  // Starts slot i's write of `targets` (copied); false when still busy, as above.
  bool post_write(int i, std::span<const double> targets) noexcept;
  // Until slot i's posted exchange is done or `until` passes. true: done, `status` is its result
  // (and, after a read, state(i) is the arm's). false: it is still running; the slot stays busy
  // and the next post or join finds out when it ends.
  bool join(int i, TimePoint until, hal::IoStatus& status) noexcept;
  const hal::JointState& state(int i) const noexcept { return slots_[i].state; }

 private:
  enum class Job : std::uint8_t { kRead, kWrite, kQuit };
  struct Slot {
    hal::Arm* arm = nullptr;
    std::mutex mutex;
    std::condition_variable cv;
    Job job = Job::kRead;
    std::uint64_t posted = 0, finished = 0;  // under mutex
    std::array<double, hal::kMaxArmJoints> targets{};
    int target_count = 0;
    hal::JointState state{};
    hal::IoStatus status = hal::IoStatus::kOk;
    std::thread thread;
  };
  bool post(int i, Job job) noexcept;
  static void serve(Slot& s) noexcept;

  std::array<Slot, kMaxWorkers> slots_{};
  int count_ = 0;
};

}  // namespace avaloha::host
