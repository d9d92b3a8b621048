// Re-renders a 3-arm scripted episode in the 2-arm scene (the paper's non-AV configurations).
#pragma once

#include <string>
#include <vector>

namespace avaloha::app {

// Writes `out` (never over an existing file); throws std::runtime_error / sim::SimError naming
// the file and what is wrong. joint_names: the 3-arm episode's, in loop order.
void rerender_two_arm(const std::string& in, const std::string& out, int width, int height,
                      const std::vector<std::string>& joint_names);

}  // namespace avaloha::app
