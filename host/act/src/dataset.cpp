// ACT's training data: episodes read from HDF5 into memory at the model's image size, and their
// MEAN_STD statistics. Torch-free.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "hal/json_file.hpp"
#include "host/act/train.hpp"
#include "host/episode_reader.hpp"

namespace avaloha::act {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::int64_t Dataset::frames() const noexcept {
  std::int64_t n = 0;
  for (const auto& e : episodes)
    n += e.length;
  return n;
}

void resize_rgb(const std::uint8_t* src, int sw, int sh, std::uint8_t* dst, int dw, int dh) {
  if (sw == dw && sh == dh) {
    std::copy(src, src + static_cast<std::size_t>(sw) * sh * 3, dst);
    return;
  }
  // Downscaling by more than 2x averages boxes first (bilinear alone would alias).
  const double fx = static_cast<double>(sw) / dw, fy = static_cast<double>(sh) / dh;
  for (int y = 0; y < dh; ++y) {
    for (int x = 0; x < dw; ++x) {
      if (fx >= 2.0 && fy >= 2.0) {
        const int x0 = static_cast<int>(x * fx),
                  x1 = std::max(x0 + 1, static_cast<int>((x + 1) * fx));
        const int y0 = static_cast<int>(y * fy),
                  y1 = std::max(y0 + 1, static_cast<int>((y + 1) * fy));
        for (int c = 0; c < 3; ++c) {
          int sum = 0;
          for (int yy = y0; yy < std::min(y1, sh); ++yy)
            for (int xx = x0; xx < std::min(x1, sw); ++xx)
              sum += src[(static_cast<std::size_t>(yy) * sw + xx) * 3 + c];
          const int n = (std::min(y1, sh) - y0) * (std::min(x1, sw) - x0);
          dst[(static_cast<std::size_t>(y) * dw + x) * 3 + c] =
              static_cast<std::uint8_t>((sum + n / 2) / n);
        }
        continue;
      }
      const double sx = std::clamp((x + 0.5) * fx - 0.5, 0.0, sw - 1.0);
      const double sy = std::clamp((y + 0.5) * fy - 0.5, 0.0, sh - 1.0);
      const int ix = static_cast<int>(sx), iy = static_cast<int>(sy);
      const int jx = std::min(ix + 1, sw - 1), jy = std::min(iy + 1, sh - 1);
      const double ax = sx - ix, ay = sy - iy;
      for (int c = 0; c < 3; ++c) {
        auto px = [&](int xx, int yy) {
          return static_cast<double>(src[(static_cast<std::size_t>(yy) * sw + xx) * 3 + c]);
        };
        const double v = (1 - ay) * ((1 - ax) * px(ix, iy) + ax * px(jx, iy)) +
                         ay * ((1 - ax) * px(ix, jy) + ax * px(jx, jy));
        dst[(static_cast<std::size_t>(y) * dw + x) * 3 + c] =
            static_cast<std::uint8_t>(std::lround(std::clamp(v, 0.0, 255.0)));
      }
    }
  }
}

Dataset load_dataset(const std::string& dir, const std::vector<std::string>& cameras, int height,
                     int width, int max_episodes, const std::function<void(int, int)>& progress) {
  if (!fs::is_directory(dir)) throw std::runtime_error("dataset " + dir + " is not a folder");
  auto files = host::list_episode_files(dir);
  if (files.empty())
    throw std::runtime_error("dataset " + dir +
                             " has no episode_*.hdf5 (record some with avaloha collect)");
  if (max_episodes > 0 && static_cast<int>(files.size()) > max_episodes)
    files.resize(static_cast<std::size_t>(max_episodes));
  Dataset d;
  d.cameras = cameras;
  d.height = height;
  d.width = width;
  const std::size_t frame_bytes = static_cast<std::size_t>(height) * width * 3;
  for (std::size_t i = 0; i < files.size(); ++i) {
    const auto path = files[i].string();
    host::EpisodeReader r(path);
    if (i == 0) {
      d.state_dim = d.action_dim = r.joints();
    } else if (r.joints() != d.state_dim) {
      throw std::runtime_error(path + " has " + std::to_string(r.joints()) + " joints, " +
                               files[0].string() + " has " + std::to_string(d.state_dim) +
                               ": one dataset holds one robot (3-arm 21 or 2-arm 14)");
    }
    Episode e;
    e.source = path;
    e.length = r.ticks();
    e.state.assign(r.qpos().begin(), r.qpos().end());
    e.action.assign(r.action().begin(), r.action().end());
    if (r.has_dataset("observations/intervention")) {
      std::int64_t rows = 0;
      int cols = 0;
      const auto who = r.matrix("observations/intervention", rows, cols);
      if (rows != e.length)
        throw std::runtime_error(path + ": /observations/intervention has " + std::to_string(rows) +
                                 " rows for " + std::to_string(e.length) +
                                 " ticks (damaged file?)");
      e.intervention.assign(static_cast<std::size_t>(e.length), 0);
      for (std::int64_t t = 0; t < rows; ++t)
        for (int a = 0; a < cols; ++a)
          if (who[static_cast<std::size_t>(t * cols + a)] != 0.0)
            e.intervention[static_cast<std::size_t>(t)] = 1;
    }
    std::vector<std::uint8_t> rgb;
    for (const auto& cam : cameras) {
      if (std::find(r.cameras().begin(), r.cameras().end(), cam) == r.cameras().end()) {
        std::string have;
        for (const auto& c : r.cameras())
          have += " " + c;
        throw std::runtime_error(path + " has no camera " + cam +
                                 " (it has:" + (have.empty() ? " none" : have) +
                                 "); non-AV configurations train on the --two-arm re-render");
      }
      std::vector<std::uint8_t> frames(frame_bytes * static_cast<std::size_t>(e.length));
      for (std::int64_t t = 0; t < e.length; ++t) {
        int w = 0, h = 0;
        r.frame(cam, t, rgb, w, h);
        resize_rgb(rgb.data(), w, h, frames.data() + frame_bytes * static_cast<std::size_t>(t),
                   width, height);
      }
      e.frames.push_back(std::move(frames));
    }
    d.episodes.push_back(std::move(e));
    if (progress) progress(static_cast<int>(i + 1), static_cast<int>(files.size()));
  }
  return d;
}

NormStats compute_stats(const Dataset& data, double min_std) {
  NormStats s = NormStats::imagenet_images(data.cameras);
  auto moments = [&](bool state, int dim, std::vector<float>& mean, std::vector<float>& std_out) {
    std::vector<double> sum(dim, 0.0), sq(dim, 0.0);
    std::vector<float> lo(dim, std::numeric_limits<float>::infinity()),
        hi(dim, -std::numeric_limits<float>::infinity());
    std::int64_t n = 0;
    for (const auto& e : data.episodes) {
      const auto& v = state ? e.state : e.action;
      for (std::int64_t t = 0; t < e.length; ++t, ++n)
        for (int k = 0; k < dim; ++k) {
          const double x = v[static_cast<std::size_t>(t) * dim + k];
          sum[k] += x;
          sq[k] += x * x;
          lo[k] = std::min(lo[k], static_cast<float>(x));
          hi[k] = std::max(hi[k], static_cast<float>(x));
        }
    }
    // The statistics LeRobot computes besides mean and std, written with the checkpoint.
    const std::string key = state ? "observation.state" : "action";
    if (n > 0) {
      s.extra[key + ".min"] = {{dim}, lo};
      s.extra[key + ".max"] = {{dim}, hi};
    }
    s.extra[key + ".count"] = {{1}, {static_cast<float>(n)}};
    mean.resize(dim);
    std_out.resize(dim);
    for (int k = 0; k < dim; ++k) {
      const double m = n ? sum[k] / n : 0.0;
      const double var = n ? std::max(0.0, sq[k] / n - m * m) : 0.0;
      mean[k] = static_cast<float>(m);
      std_out[k] = static_cast<float>(std::max(std::sqrt(var), min_std));
    }
  };
  moments(true, data.state_dim, s.state_mean, s.state_std);
  moments(false, data.action_dim, s.action_mean, s.action_std);
  return s;
}

}  // namespace avaloha::act
