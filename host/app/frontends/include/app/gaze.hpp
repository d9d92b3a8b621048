// How well the AV arm watched its points (a look_at session's episode): the gaze error of the
// camera where the physics put it and of the pose it was commanded to, per point.
#pragma once

#include <array>
#include <vector>

#include "host/episode_reader.hpp"

namespace avaloha::app {

struct GazePoint {
  std::array<double, 3> point{};
  double final_error_rad = 0;      // camera axis vs the point, at the point's last tick
  double final_distance_m = 0;     // camera to point, then
  double commanded_error_rad = 0;  // the same for the commanded joints (the IK's answer)
  int settled_after_ticks = -1;    // from when on the error stayed under 0.02 rad (-1: never)
  int ticks = 0;
};

// The middle arm's recorded joints (qpos) and commands (action), columns 14..20 of a 3-arm
// episode; tick t watches points[t / ticks_per_point]. Throws ConfigError for a 2-arm episode.
std::vector<GazePoint> gaze_errors(const host::EpisodeReader& episode,
                                   const std::vector<std::array<double, 3>>& points,
                                   int ticks_per_point);

}  // namespace avaloha::app
