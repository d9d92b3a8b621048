// The main job on the embedded simulation (`avaloha demo`).
#pragma once

#include <cstdint>
#include <string>

namespace avaloha::cli {

struct SimDemoOptions {
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  int width = 640, height = 480;
  std::string out = "out/demo";
  bool json = false;
};
int run_sim_demo(const SimDemoOptions& options);

}  // namespace avaloha::cli
