// A LeRobot v3.0 dataset as ACT's training set: the same act::Dataset `avaloha train` builds from
// our HDF5 folders (state = observation.state, action, each camera's frames decoded from its MP4
// at from_timestamp + k / fps and resized to the model's input), so training takes either.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "host/act/train.hpp"

namespace avaloha::app {

// True when `dir` holds meta/info.json (a LeRobot dataset, not a folder of HDF5 episodes).
bool is_lerobot_dataset(const std::string& dir);

// `cameras` are our names (zed_cam_left); the dataset's keys are observation.images.<name>.
// Throws ConfigError naming the file, the camera or the frame (a camera the dataset lacks, a
// frame more than 1e-4 s from where it belongs, LeRobot's own tolerance).
act::Dataset load_lerobot_training_set(
    const std::string& dir, const std::vector<std::string>& cameras, int height, int width,
    int max_episodes = 0, const std::function<void(int done, int total)>& progress = {});

}  // namespace avaloha::app
