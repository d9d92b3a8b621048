// Each camera's MP4 files decoded once, front to back, each frame put into the episode its
// presentation time belongs to (LeRobot's from_timestamp + k / fps, within its 1e-4 s).
#include "app/lerobot_training_set.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>

#include "app/config_error.hpp"
#include "app/lerobot_dataset.hpp"
#include "app/mp4_video.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;

bool is_lerobot_dataset(const std::string& dir) {
  std::error_code ec;
  return fs::is_regular_file(fs::path(dir) / "meta" / "info.json", ec);
}

act::Dataset load_lerobot_training_set(const std::string& dir,
                                       const std::vector<std::string>& cameras, int height,
                                       int width, int max_episodes,
                                       const std::function<void(int done, int total)>& progress) {
  const LeRobotDataset d = read_lerobot_dataset(dir);
  act::Dataset out;
  out.cameras = cameras;
  out.height = height;
  out.width = width;
  std::int64_t n = static_cast<std::int64_t>(d.episode_rows.size());
  if (max_episodes > 0) n = std::min<std::int64_t>(n, max_episodes);
  std::vector<std::string> keys;
  for (const auto& cam : cameras) {
    const std::string key = "observation.images." + cam;
    if (std::find(d.cameras.begin(), d.cameras.end(), key) == d.cameras.end()) {
      std::string have;
      for (const auto& c : d.cameras)
        have += (have.empty() ? "" : ", ") + c;
      throw ConfigError(dir + " has no camera " + key +
                        " (it has: " + (have.empty() ? "none" : have) + ")");
    }
    keys.push_back(key);
  }
  const std::size_t frame_bytes = static_cast<std::size_t>(height) * width * 3;
  for (std::int64_t e = 0; e < n; ++e) {
    const auto data = read_lerobot_episode(d, e);
    if (data.state_dim == 0)
      throw ConfigError(dir + ": no observation.state (ACT's robot state) in the data");
    if (e == 0) {
      out.state_dim = data.state_dim;
      out.action_dim = data.action_dim;
    } else if (data.state_dim != out.state_dim || data.action_dim != out.action_dim) {
      throw ConfigError(dir + " episode " + std::to_string(e) +
                        " has other dimensions than episode 0");
    }
    act::Episode ep;
    ep.source = dir + " episode " + std::to_string(e);
    ep.length = data.length;
    ep.state.assign(data.state.begin(), data.state.end());
    ep.action.assign(data.action.begin(), data.action.end());
    if (data.intervention_dim > 0) {
      if (static_cast<std::int64_t>(data.intervention.size()) !=
          data.length * data.intervention_dim)
        throw ConfigError(dir + " episode " + std::to_string(e) +
                          ": avaloha.intervention has other rows than action");
      ep.intervention.assign(static_cast<std::size_t>(data.length), 0);
      for (std::int64_t t = 0; t < data.length; ++t)
        for (int a = 0; a < data.intervention_dim; ++a)
          if (data.intervention[static_cast<std::size_t>(t * data.intervention_dim + a)] != 0)
            ep.intervention[static_cast<std::size_t>(t)] = 1;
    }
    ep.frames.assign(cameras.size(), {});
    for (auto& f : ep.frames)
      f.assign(frame_bytes * static_cast<std::size_t>(data.length), 0);
    out.episodes.push_back(std::move(ep));
  }
  // The frames: per camera, each file once in order; a frame belongs to the episode whose span
  // holds its time, at index round((t - from) * fps), and must sit within 1e-4 s of it.
  for (std::size_t c = 0; c < keys.size(); ++c) {
    std::map<std::string, std::vector<std::int64_t>> by_file;  // file -> episodes in it
    for (std::int64_t e = 0; e < n; ++e)
      by_file[d.video_file(d.episode_rows[static_cast<std::size_t>(e)], keys[c])].push_back(e);
    for (const auto& [file, eps] : by_file) {
      Mp4Reader r(file);
      DecodedFrame f;
      std::vector<std::int64_t> got(eps.size(), 0);
      while (r.next(f)) {
        for (std::size_t k = 0; k < eps.size(); ++k) {
          const auto& row = d.episode_rows[static_cast<std::size_t>(eps[k])];
          double from = 0, to = 0;
          for (const auto& v : row.videos)
            if (v.key == keys[c]) {
              from = v.from_timestamp;
              to = v.to_timestamp;
            }
          if (f.pts_s < from - 1e-4 || f.pts_s >= to - 1e-4) continue;
          const auto i = static_cast<std::int64_t>(std::llround((f.pts_s - from) * d.fps));
          if (i < 0 || i >= row.length ||
              std::abs(f.pts_s - (from + static_cast<double>(i) / d.fps)) > 1e-4)
            throw ConfigError(file + ": a frame at " + std::to_string(f.pts_s) +
                              " s is not at a frame time of episode " + std::to_string(row.index) +
                              " (from_timestamp + k / fps, within 1e-4 s)");
          auto& dst = out.episodes[static_cast<std::size_t>(eps[k])].frames[c];
          act::resize_rgb(f.rgb.data(), f.width, f.height,
                          dst.data() + static_cast<std::size_t>(i) * frame_bytes, width, height);
          ++got[k];
          break;
        }
      }
      for (std::size_t k = 0; k < eps.size(); ++k) {
        const auto& row = d.episode_rows[static_cast<std::size_t>(eps[k])];
        if (got[k] != row.length)
          throw ConfigError(file + ": episode " + std::to_string(row.index) + " has " +
                            std::to_string(got[k]) + " frames of " + std::to_string(row.length));
      }
    }
    if (progress) progress(static_cast<int>(c + 1), static_cast<int>(keys.size()));
  }
  return out;
}

}  // namespace avaloha::app
