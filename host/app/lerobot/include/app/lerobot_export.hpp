// A folder of our HDF5 episodes as a LeRobot v3.0 dataset (docs/DATASETS.md has the mapping and
// ../shared/docs/lerobot_dataset_facts.md the format): meta/info.json, meta/stats.json,
// meta/tasks.parquet, meta/episodes, data and one MP4 stream per camera, files rolled over at
// LeRobot's sizes. Written into OUT.partial and renamed to OUT at the end, so an interrupted export
// never leaves a folder that looks like a whole dataset; the next export starts that one clean.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/mp4_video.hpp"

namespace avaloha::app {

struct LeRobotExportRequest {
  std::string from;  // a folder of episode_*.hdf5 (and index.json, as avaloha collect writes)
  std::string out;   // the dataset folder to create (must not exist)
  Mp4Options video;  // codec, GOP, quality
  std::string task;  // the episodes' task text; empty: each episode's own task attribute
  std::vector<std::string> cameras;  // the cameras to take, in this order; empty: all
  std::string robot_type = "avaloha";
  int data_file_mb = 100;   // LeRobot's DEFAULT_DATA_FILE_SIZE_IN_MB
  int video_file_mb = 200;  // LeRobot's DEFAULT_VIDEO_FILE_SIZE_IN_MB
  int chunk_size = 1000;    // files per chunk folder
  const std::atomic<bool>* stop = nullptr;
};

struct LeRobotExportProgress {
  int episode = 0, episodes = 0;              // episodes done, of
  std::int64_t frames = 0, total_frames = 0;  // frames done, of
  double elapsed_s = 0, left_s = 0;           // left: at the rate so far
};

struct LeRobotExportReport {
  std::string out;
  int episodes = 0, tasks = 0, fps = 0;
  std::int64_t frames = 0;
  std::vector<std::string> cameras, features;
  int data_files = 0, video_files = 0;
  double seconds = 0;
  bool interrupted = false;  // stopped: nothing under `out`, the partial folder removed
  bool restarted = false;    // an earlier export's partial folder was found and started clean
  nlohmann::json to_json() const;
};

// Throws ConfigError naming the flag or the file at fault (no episodes, episodes of different
// robots, rates or cameras, an existing OUT, a frame size the codec cannot take).
LeRobotExportReport export_lerobot(
    const LeRobotExportRequest& request,
    const std::function<void(const LeRobotExportProgress&)>& progress = {});

// Statistics as LeRobot's compute_stats gives them: per dimension min, max, mean, population
// std, the 1/10/50/90/99 % quantiles (linear interpolation) and the count.
struct FeatureStats {
  std::vector<double> min, max, mean, std, q01, q10, q50, q90, q99;
  std::int64_t count = 0;
};
// `values`: rows x dim, row-major.
FeatureStats vector_stats(const std::vector<double>& values, std::int64_t rows, int dim);
// Episodes' stats folded as LeRobot's aggregate_stats does: min of mins, max of maxes, the
// count-weighted mean, the pooled variance, counts summed; quantiles kept as the envelope (the
// lowest for q <= 50, the highest above).
FeatureStats aggregate_stats(const std::vector<FeatureStats>& parts);
// meta/stats.json's form: {min: [..], ...}; an image's per-channel values as [[[c0]], [[c1]], ..].
nlohmann::json stats_json(const FeatureStats& s, bool image);

}  // namespace avaloha::app
