// No allocation in the per-tick transaction after configure: counted over 1000 transactions.
#include <gtest/gtest.h>

#include <vector>

#include "protocol/control_table.hpp"
#include "support/count_allocations.hpp"
#include "support/fwsim_fixture.hpp"

namespace {
std::vector<int>* volatile g_sink = nullptr;
}  // namespace

namespace avaloha::testing {
namespace {

namespace p = avaloha::protocol;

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
    CountAllocations c;
    for (int k = 0; k < 500; ++k) {
      goals.set(0, 2048 + k % 100);
      ok += bus->transact(goals, sync).ok;
      ok += bus->transact(goals, fast).ok;
    }
    allocations = c.allocations();
  }
  EXPECT_EQ(ok, 1000u * 9u);
  EXPECT_EQ(allocations, 0u);
}

TEST(NoAllocation, TheCounterSeesAllocations) {
  std::size_t allocations = 0;
  {
    CountAllocations c;
    g_sink = new std::vector<int>(100);
    allocations = c.allocations();
  }
  delete g_sink;
  EXPECT_GE(allocations, 2u);
}

}  // namespace
}  // namespace avaloha::testing
