// Test helper: replaces global operator new/delete to count allocations inside a scope. Include
// it in exactly one source file of a test binary (it defines the replacements).
#pragma once

#include <atomic>
#include <cstdlib>
#include <new>

// The replacements pair malloc with free on purpose.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

namespace avaloha::testing {
inline std::atomic<std::size_t> g_allocations{0};
inline std::atomic<bool> g_counting{false};

// Counts every operator new while it lives; allocations() is the count so far.
class CountAllocations {
 public:
  CountAllocations() {
    g_allocations = 0;
    g_counting = true;
  }
  ~CountAllocations() { g_counting = false; }
  CountAllocations(const CountAllocations&) = delete;
  CountAllocations& operator=(const CountAllocations&) = delete;
  std::size_t allocations() const { return g_allocations.load(); }
};
}  // namespace avaloha::testing

void* operator new(std::size_t n) {
  if (avaloha::testing::g_counting.load(std::memory_order_relaxed))
    avaloha::testing::g_allocations.fetch_add(1);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  return operator new(n);
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete[](void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  std::free(p);
}
