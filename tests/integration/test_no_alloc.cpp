// No allocation in the per-tick transaction after configure: counted over 1000 transactions.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "protocol/control_table.hpp"
#include "support/fwsim_fixture.hpp"

// The replacements pair malloc with free on purpose.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

namespace {
std::atomic<std::size_t> g_allocations{0};
std::atomic<bool> g_counting{false};
std::vector<int>* volatile g_sink = nullptr;
}  // namespace

void* operator new(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1);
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

namespace avaloha::testing {
namespace {

namespace p = avaloha::protocol;

struct Counting {
  Counting() {
    g_allocations = 0;
    g_counting = true;
  }
  ~Counting() { g_counting = false; }
};

TEST(NoAllocation, ThousandTransactionsAllocateNothing) {
  auto sim = start_fwsim({"--bus", "arm=vx300s"});
  ASSERT_TRUE(sim);
  auto bus = open_bus(sim->pty("arm"));
  ASSERT_TRUE(bus);
  const auto ids = id_range(1, 9);
  hal::WriteGroup goals({1, 2, 4, 6, 7, 8, 9}, p::reg::kGoalPosition, 4);
  hal::ReadGroup sync(ids, p::reg::kPresentCurrent, 10, false);
  hal::ReadGroup fast(ids, p::reg::kPresentCurrent, 10, true);
  std::size_t ok = 0;
  std::size_t allocations = 0;
  {
    Counting c;
    for (int k = 0; k < 500; ++k) {
      goals.set(0, 2048 + k % 100);
      ok += bus->transact(goals, sync).ok;
      ok += bus->transact(goals, fast).ok;
    }
    allocations = g_allocations.load();
  }
  EXPECT_EQ(ok, 1000u * 9u);
  EXPECT_EQ(allocations, 0u);
}

TEST(NoAllocation, TheCounterSeesAllocations) {
  std::size_t allocations = 0;
  {
    Counting c;
    g_sink = new std::vector<int>(100);
    allocations = g_allocations.load();
  }
  delete g_sink;
  EXPECT_GE(allocations, 2u);
}

}  // namespace
}  // namespace avaloha::testing
