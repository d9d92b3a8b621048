// ACT trained by LeRobot's own `lerobot-train` on our episodes, with the hyper-parameters of our
// presets: the episodes exported with the configuration's cameras only (lerobot-train takes every
// camera a dataset has), the command built from the request, run, and its checkpoints put where
// `avaloha eval` and the sweep look (OUT/checkpoints, LeRobot's layout either way).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/mp4_video.hpp"

namespace avaloha::app {

struct LeRobotTrainRequest {
  std::string dataset;        // a folder of our HDF5 episodes, or a LeRobot v3.0 dataset
  std::string configuration;  // the paper's camera configuration (AV, Static+Wrist, ...)
  std::string out;
  std::string preset = "compact";  // lerobot or compact: the models LeRobot builds
  std::string image = "96x128";    // must be the dataset's frame size (LeRobot does not resize)
  int steps = 2000, batch = 8, chunk = 50, checkpoint_every = 500, log_every = 50;
  double lr = 1e-5, lr_backbone = 1e-5, dropout = -1;
  std::uint64_t seed = 0;
  std::string device = "cpu";
  std::vector<std::string> command = {"lerobot-train"};  // the cluster's Python's entry point
  std::vector<std::string> extra;                        // more lerobot-train arguments, last
  VideoCodec codec = VideoCodec::kAv1;                   // of the export
};

struct LeRobotTrainPlan {
  std::string dataset_root;  // the LeRobot dataset lerobot-train reads
  bool export_needed = false;
  bool resuming = false;          // lerobot-train resumes from OUT/lerobot/checkpoints/last
  std::vector<std::string> argv;  // the whole command line
  nlohmann::json to_json() const;
};

// Checks the request and builds the command; throws ConfigError naming the flag (a preset LeRobot
// cannot build, a dataset with other cameras or another frame size than asked).
LeRobotTrainPlan plan_lerobot_train(const LeRobotTrainRequest& request);

// "a b  c" -> {"a", "b", "c"}: a command written as one string (a sweep file's lerobot_train).
std::vector<std::string> command_words(const std::string& text);

struct LeRobotTrainResult {
  int exit_code = 0;       // lerobot-train's
  std::string checkpoint;  // OUT/checkpoints/last (what eval takes)
  nlohmann::json log;      // what OUT/train_log.json holds (written when it succeeded)
};

// With OUT locked (one training a folder): exports the dataset if the plan needs it, runs
// lerobot-train (its output passed through), links OUT/checkpoints to the checkpoints it wrote
// and writes OUT/train_log.json. Throws ConfigError when it cannot be started (named).
LeRobotTrainResult run_lerobot_train(const LeRobotTrainRequest& request,
                                     const LeRobotTrainPlan& plan);

}  // namespace avaloha::app
