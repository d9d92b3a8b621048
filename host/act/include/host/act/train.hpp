// Training ACT on our episodes: the dataset in memory (cameras resized to the model's input),
// statistics, and the training loop (L1 + KL, AdamW with a backbone group, gradient clipping,
// checkpoints in LeRobot's layout, resume). Torch stays in the implementation.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "host/act/policy.hpp"

namespace avaloha::act {

struct Episode {
  std::string source;
  std::int64_t length = 0;
  std::vector<float> state, action;               // length x state_dim / action_dim
  std::vector<std::vector<std::uint8_t>> frames;  // per camera: length x H x W x 3 (RGB)
  // Per tick, 1 where an operator or the demonstrator commanded (any arm of
  // /observations/intervention), 0 where the policy did; empty for a demonstration (all 1).
  std::vector<std::uint8_t> intervention;
};

struct Dataset {
  std::vector<std::string> cameras;
  int height = 0, width = 0, state_dim = 0, action_dim = 0;
  std::vector<Episode> episodes;
  std::int64_t frames() const noexcept;
};

// The episodes of a dataset folder (the files index.json keeps when there is one, else every
// episode_*.hdf5), `cameras` resized to height x width, observations/qpos as the state and
// action as the action, /observations/intervention where the file has it. Throws std::runtime_error
// naming the file and what is wrong (a camera not recorded, joints that differ between episodes, an
// empty folder).
Dataset load_dataset(const std::string& dir, const std::vector<std::string>& cameras, int height,
                     int width, int max_episodes = 0,
                     const std::function<void(int done, int total)>& progress = {});

// Bilinear resize of an RGB image (rows top-down); the identity when the sizes agree.
void resize_rgb(const std::uint8_t* src, int src_w, int src_h, std::uint8_t* dst, int dst_w,
                int dst_h);

// MEAN_STD over every frame of every episode; a spread below min_std becomes min_std (the
// original ACT clips at 0.01; a joint that never moves would otherwise blow up). Cameras get
// ImageNet statistics, as LeRobot uses by default.
NormStats compute_stats(const Dataset& data, double min_std = 0.01);

// Which ticks of a shared-control or DAgger episode are training targets (a demonstration's are
// all): kOperator (the default) the operator's or demonstrator's only, as HG-DAgger aggregates
// the expert's labels and never the policy's own actions, which would teach it what it already
// did on the way to the failure; kAll every tick; kWeighted every tick, the policy's at
// policy_weight in the L1. A chunk's rows the policy commanded are padding under kOperator.
enum class Labels : std::uint8_t { kOperator, kAll, kWeighted };

struct TrainOptions {
  int steps = 1000, batch = 8;
  Labels labels = Labels::kOperator;
  double policy_weight = 0.1;  // kWeighted
  std::uint64_t seed = 0;
  int checkpoint_every = 500, log_every = 50;
  double grad_clip = 10.0;
  std::string out;             // checkpoints go to out/checkpoints/<step>/
  bool resume = false;         // continue from out/checkpoints/last
  std::string device = "cpu";  // "cpu" or "cuda" (a CUDA build of libtorch)
  int threads = 2;
  // Several processes training one model (c10d: Gloo on the CPU, NCCL with CUDA): each rank
  // draws the same global batch of `batch` samples and computes its share (batch / world), the
  // gradients are summed so that they are the global batch's; only rank 0 writes checkpoints.
  int rank = 0, world = 1;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
};

// Rank, world size and rendezvous from the environment a launcher sets: RANK / WORLD_SIZE (any
// launcher, torchrun's) or SLURM_PROCID / SLURM_NTASKS (srun), MASTER_ADDR / MASTER_PORT
// (default 127.0.0.1:29500). Throws std::invalid_argument for values that do not fit.
void ranks_from_environment(TrainOptions& o);

struct TrainProgress {
  int step = 0, steps = 0;
  double loss = 0, l1 = 0, kl = 0;
  double steps_per_s = 0, samples_per_s = 0, seconds_left = 0;
};

struct TrainResult {
  int first_step = 0, last_step = 0;
  double loss = 0, l1 = 0;  // mean over the last log window
  double step_ms = 0;       // mean wall time of a step
  std::string checkpoint;   // the last one written
  bool stopped = false;     // by the stop flag (a checkpoint was written first)
};

// Trains `policy` in place. With resume, the policy, optimizer and step come from the last
// checkpoint under out/ (the policy passed in is replaced). Each step's samples and torch's
// random draws are seeded from (seed, step), so a resumed run continues the same sequence.
TrainResult train(ActPolicy& policy, const Dataset& data, const TrainOptions& options,
                  const std::function<void(const TrainProgress&)>& progress = {},
                  const std::atomic<bool>* stop = nullptr);

// The newest checkpoint folder under out/checkpoints (its pretrained_model/), or "".
std::string last_checkpoint(const std::string& out);

}  // namespace avaloha::act
