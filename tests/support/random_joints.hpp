// Test helper: joint vectors drawn uniformly inside an arm's range from a seeded generator.
#pragma once

#include <random>

#include "host/kin/chain.hpp"

namespace avaloha::testing {

// Each joint uniform in [lower + margin, upper - margin].
inline kin::JointVector random_q(const kin::Chain& c, std::mt19937_64& rng, double margin = 0) {
  kin::JointVector q(c.dof());
  for (int j = 0; j < c.dof(); ++j) {
    std::uniform_real_distribution<double> u(c.lower()[j] + margin, c.upper()[j] - margin);
    q[j] = u(rng);
  }
  return q;
}

}  // namespace avaloha::testing
