// A LeRobot v3.0 dataset read back (ours, or one anybody wrote with LeRobot): meta/info.json,
// meta/tasks.parquet, meta/episodes, meta/stats.json, checked against the rules a loader relies
// on (../shared/docs/lerobot_dataset_facts.md, section 0). What it cannot read is named.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace avaloha::app {

struct LeRobotFeature {
  std::string name, dtype;
  std::vector<std::int64_t> shape;
  bool has_stats = false;
  double mean_first = 0, std_first = 0;  // the first dimension's (channel's), for a summary
  std::size_t stat_size = 0;
};

struct LeRobotEpisode {
  std::int64_t index = 0, length = 0, from = 0, to = 0;  // from/to: global rows [from, to)
  int data_chunk = 0, data_file = 0;
  std::vector<std::string> tasks;
  // What an avaloha export adds (avaloha/* columns): the simulation task, seed and the stage
  // reached; empty / -1 in anybody else's dataset.
  std::string sim_task;
  std::int64_t seed = -1, stage = -1;
  // Per camera key: chunk, file, from_timestamp.
  struct Video {
    std::string key;
    int chunk = 0, file = 0;
    double from_timestamp = 0, to_timestamp = 0;
  };
  std::vector<Video> videos;
};

struct LeRobotDataset {
  std::string dir, version, robot_type;
  int fps = 0;
  std::int64_t episodes = 0, frames = 0;
  std::vector<LeRobotFeature> features;
  std::vector<std::string> cameras;  // video feature keys
  std::vector<std::string> tasks;    // by task_index
  std::vector<LeRobotEpisode> episode_rows;
  nlohmann::json stats;  // meta/stats.json (null when absent)
  std::string data_path, video_path;
  nlohmann::json to_json() const;
  // The data file and the mp4 of a camera an episode lives in, as info.json's templates say.
  std::string data_file(const LeRobotEpisode& e) const;
  std::string video_file(const LeRobotEpisode& e, const std::string& key) const;
};

// One episode's rows of the data files: its actions and states, rows x dim.
struct LeRobotEpisodeData {
  std::int64_t length = 0;
  int action_dim = 0, state_dim = 0;
  std::vector<double> action, state;
  // avaloha.intervention where the dataset has it (shared control, DAgger): length x arms.
  std::vector<double> intervention;
  int intervention_dim = 0;
};
// Throws ConfigError naming the file and the column (no `action`, rows of another length).
LeRobotEpisodeData read_lerobot_episode(const LeRobotDataset& dataset, std::int64_t episode);

// Reads and checks a dataset's metadata; throws ConfigError naming the file and what is wrong
// (a version before v3.0, totals that disagree with the episodes, a tasks table without the
// pandas index, episodes out of order or not contiguous).
LeRobotDataset read_lerobot_dataset(const std::string& dir);

}  // namespace avaloha::app
