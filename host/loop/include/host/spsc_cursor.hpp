// The positions of a single-producer single-consumer ring (the slots are the owner's): the loop
// publishes without waiting, the consumer thread sleeps until something is published or the ring
// is closed. Shared by the episode recorder and the LCM telemetry.
#pragma once

#include <atomic>
#include <cstdint>

namespace avaloha::host {

class SpscCursor {
 public:
  explicit SpscCursor(std::uint64_t capacity) : capacity_(capacity) {}

  // Producer: the index of the slot to fill next (mod capacity).
  std::uint64_t next() const noexcept { return tail_.load(std::memory_order_relaxed); }
  bool full() const noexcept { return next() - head_.load(std::memory_order_acquire) >= capacity_; }
  // Producer: the slot at next() is filled; hand it over.
  void publish() noexcept {
    tail_.store(next() + 1, std::memory_order_release);
    wake();
  }
  // Consumer: waits for a published slot; false once closed and drained.
  bool wait(std::uint64_t& slot) noexcept {
    for (;;) {
      const std::uint32_t w = wake_.load(std::memory_order_acquire);
      slot = head_.load(std::memory_order_relaxed);
      if (slot != tail_.load(std::memory_order_acquire)) return true;
      if (closed_.load()) return false;
      wake_.wait(w, std::memory_order_acquire);
    }
  }
  // Consumer: the slot from wait() is free again.
  void release(std::uint64_t slot) noexcept { head_.store(slot + 1, std::memory_order_release); }
  void close() noexcept {
    closed_.store(true);
    wake();
  }
  bool closed() const noexcept { return closed_.load(std::memory_order_relaxed); }

 private:
  void wake() noexcept {
    wake_.fetch_add(1, std::memory_order_release);
    wake_.notify_one();
  }

  std::uint64_t capacity_;
  std::atomic<std::uint64_t> head_{0}, tail_{0};
  std::atomic<std::uint32_t> wake_{0};  // bumped on every publish and at close
  std::atomic<bool> closed_{false};
};

}  // namespace avaloha::host
