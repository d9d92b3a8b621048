// `avaloha sim render`: a task's cameras at its start as images and a contact sheet, and, with
// steps or actions, a replay session (the loop and its safety guard) filmed tick by tick.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "app/run_config.hpp"

namespace avaloha::app {

struct SimRenderRequest {
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  int width = 640, height = 480;
  GlChoice gl = GlChoice::kAuto;
  bool two_arm = false;
  std::string model_dir;  // empty: the built-in models
  int steps = 0;          // > 0: this many steps holding the start pose, filmed
  std::string actions;    // CSV of joint targets, one a step, filmed (instead of steps)
  std::string out = "out/render";
  std::string format = "png";              // png | jpg
  std::function<void(int, int)> progress;  // (step, steps) every 25 steps
};

struct SimRenderResult {
  std::vector<std::string> cameras, files;  // one image per camera
  std::string contact_sheet, gl;
  std::string video;  // empty: no steps
  int steps = 0, max_stage = 0;
};

// Throws ConfigError (actions that do not read, a run that fails) and sim::SimError (no GL).
SimRenderResult render_sim(const SimRenderRequest& request);

// Frames tiled in a grid of `cols`, each labelled with its name, under a title band (BGR).
cv::Mat contact_sheet(const std::vector<cv::Mat>& frames, const std::vector<std::string>& names,
                      int cols, const std::string& title);

}  // namespace avaloha::app
