// `avaloha train`'s options, shared by its two trainers: ours (train_command.cpp) and LeRobot's
// lerobot-train (train_lerobot.cpp).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace avaloha::cli {

struct TrainOptions {
  std::string dataset;
  std::vector<std::string> more_datasets;  // --add-dataset: DAgger rounds beside the demonstrations
  std::string labels = "operator";         // operator | all | weighted (act::Labels)
  double policy_weight = 0.1;
  std::string cameras = "AV", out = "out/train", preset = "small", image = "96x128";
  std::string device = "cpu", backbone_weights, backbone_norm;
  int steps = 2000, batch = 8, chunk = 50, checkpoint_every = 500, log_every = 50, threads = 2;
  int max_episodes = 0;
  double lr = 1e-5, lr_backbone = 1e-5, dropout = -1;
  std::uint64_t seed = 0;
  bool resume = false, json_out = false;
  // --trainer lerobot: LeRobot's lerobot-train with the same hyper-parameters (docs/SWEEPS.md).
  std::string trainer = "avaloha", lerobot_train = "lerobot-train", codec = "av1";
  std::vector<std::string> lerobot_args;
  bool dry_run = false;
};

// --trainer lerobot: the plan printed (--dry-run) or run; checkpoints in OUT either way.
int run_lerobot_trainer(const TrainOptions& o);

}  // namespace avaloha::cli
