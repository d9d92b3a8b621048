// The bus workers: a mutex and condition variable per slot, sequence numbers for posted and
// finished exchanges, so a join that gave up is never mistaken for the next exchange's end.
#include "host/bus_workers.hpp"

#include <algorithm>
#include <stdexcept>

namespace avaloha::host {

void BusWorkers::start(std::span<hal::Arm* const> arms) {
  stop();
  if (arms.size() > slots_.size()) throw std::invalid_argument("at most 5 bus workers");
  for (std::size_t i = 0; i < arms.size(); ++i) {
    Slot& s = slots_[i];
    std::lock_guard lock(s.mutex);
    s.arm = arms[i];
    s.posted = s.finished = 0;
  }
  // The threads inherit the loop thread's scheduling and CPU set: on one pinned core the
  // exchanges still overlap, because each mostly waits on its port.
  for (std::size_t i = 0; i < arms.size(); ++i)
    slots_[i].thread = std::thread([s = &slots_[i]] { serve(*s); });
  count_ = static_cast<int>(arms.size());
}

void BusWorkers::stop() noexcept {
  for (int i = 0; i < count_; ++i) {
    Slot& s = slots_[i];
    {
      std::unique_lock lock(s.mutex);
      s.cv.wait(lock, [&] { return s.finished == s.posted; });
      s.job = Job::kQuit;
      ++s.posted;
    }
    s.cv.notify_all();
    if (s.thread.joinable()) s.thread.join();
    s.arm = nullptr;
  }
  count_ = 0;
}

void BusWorkers::serve(Slot& s) noexcept {
  std::uint64_t done = 0;
  for (;;) {
    Job job;
    {
      std::unique_lock lock(s.mutex);
      s.cv.wait(lock, [&] { return s.posted != done; });
      job = s.job;
      done = s.posted;
    }
    if (job == Job::kQuit) return;
    // The arm is this thread's alone from the post to the finish below: the loop thread touches
    // it (and state / targets) only once it has seen `finished` catch up, under the mutex.
    hal::IoStatus status;
    if (job == Job::kRead)
      status = s.arm->read(s.state);
    else
      status = s.arm->write(std::span<const double>(s.targets.data(), s.target_count));
    {
      std::lock_guard lock(s.mutex);
      s.status = status;
      s.finished = done;
    }
    s.cv.notify_all();
  }
}

bool BusWorkers::post(int i, Job job) noexcept {
  Slot& s = slots_[i];
  {
    std::lock_guard lock(s.mutex);
    if (s.finished != s.posted) return false;
    s.job = job;
    ++s.posted;
  }
  s.cv.notify_all();
  return true;
}

bool BusWorkers::post_read(int i) noexcept {
  return post(i, Job::kRead);
}

bool BusWorkers::post_write(int i, std::span<const double> targets) noexcept {
  Slot& s = slots_[i];
  {
    std::lock_guard lock(s.mutex);
    if (s.finished != s.posted) return false;
  }
  // Idle: the worker waits for the next post, so the targets are the loop thread's to fill.
  s.target_count = static_cast<int>(std::min(targets.size(), s.targets.size()));
  std::copy_n(targets.begin(), s.target_count, s.targets.begin());
  return post(i, Job::kWrite);
}

bool BusWorkers::join(int i, TimePoint until, hal::IoStatus& status) noexcept {
  Slot& s = slots_[i];
  std::unique_lock lock(s.mutex);
  if (!s.cv.wait_until(lock, until, [&] { return s.finished == s.posted; })) return false;
  status = s.status;
  return true;
}

}  // namespace avaloha::host
