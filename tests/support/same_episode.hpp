// Two recorded episodes equal bit for bit: joints, commands and the named series (a replay's or
// a rerun's check).
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <initializer_list>
#include <string>

#include "host/episode_reader.hpp"

namespace avaloha::testing {

inline void expect_same_episode(const std::string& first, const std::string& again,
                                std::initializer_list<const char*> series) {
  const host::EpisodeReader a(first), b(again);
  EXPECT_EQ(a.qpos(), b.qpos());
  EXPECT_EQ(a.action(), b.action());
  for (const char* d : series) {
    std::int64_t ra = 0, rb = 0;
    int ca = 0, cb = 0;
    EXPECT_EQ(a.matrix(d, ra, ca), b.matrix(d, rb, cb)) << d;
    EXPECT_GT(ra, 0) << d;
  }
}

}  // namespace avaloha::testing
