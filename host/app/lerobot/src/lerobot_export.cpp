// The export: episodes read one at a time (joints whole, camera frames one by one into their
// encoders), the data table and the episode rows built as they go, statistics per episode and
// folded at the end, every file written under OUT.partial and the folder renamed when whole.
#include "app/lerobot_export.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>

#include "app/config_error.hpp"
#include "app/folder_lock.hpp"
#include "host/episode_reader.hpp"
#include "parquet/parquet.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr const char* kDataPath = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
constexpr const char* kVideoPath =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
constexpr const char* kQuantiles[] = {"q01", "q10", "q50", "q90", "q99"};
constexpr double kQuantileAt[] = {0.01, 0.10, 0.50, 0.90, 0.99};

std::string chunk_file(int chunk, int file) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "chunk-%03d/file-%03d", chunk, file);
  return buf;
}

// Chunk and file numbering as LeRobot's update_chunk_file_indices: files 0..chunk_size-1 in a
// chunk, then the next chunk.
struct FileIndex {
  int chunk = 0, file = 0;
  void advance(int chunk_size) {
    if (++file >= chunk_size) {
      file = 0;
      ++chunk;
    }
  }
};

double quantile(std::vector<double>& sorted_scratch, double q) {
  const std::size_t n = sorted_scratch.size();
  if (n == 0) return 0;
  const double pos = q * static_cast<double>(n - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(n - 1, lo + 1);
  const double f = pos - static_cast<double>(lo);
  return sorted_scratch[lo] + f * (sorted_scratch[hi] - sorted_scratch[lo]);
}

std::vector<double>& stat_of(FeatureStats& s, int q) {
  switch (q) {
    case 0:
      return s.q01;
    case 1:
      return s.q10;
    case 2:
      return s.q50;
    case 3:
      return s.q90;
    default:
      return s.q99;
  }
}

// LeRobot's sample_indices / estimate_num_samples: about len^0.75 frames (at least 100, at most
// 10000, never more than the episode), evenly spread, rounded.
std::vector<std::int64_t> sample_indices(std::int64_t len) {
  const double want = std::clamp(std::pow(static_cast<double>(len), 0.75), 100.0, 10000.0);
  const std::int64_t n = std::min<std::int64_t>(len, static_cast<std::int64_t>(want));
  std::vector<std::int64_t> idx;
  for (std::int64_t i = 0; i < n; ++i)
    idx.push_back(n == 1 ? 0
                         : std::llround(static_cast<double>(i) * static_cast<double>(len - 1) /
                                        static_cast<double>(n - 1)));
  return idx;
}

// One episode's image statistics: the sampled frames, each downsampled as LeRobot's
// auto_downsample_height_width does (by int(max side / 150) when a side is 300 or more), per
// channel over the pixels, in 0..1; the count is the number of frames sampled.
class ImageStats {
 public:
  void add(const std::vector<std::uint8_t>& rgb, int width, int height) {
    const int side = std::max(width, height);
    const int step = side < 300 ? 1 : side / 150;
    for (int y = 0; y < height; y += step)
      for (int x = 0; x < width; x += step)
        for (int c = 0; c < 3; ++c)
          values_[c].push_back(
              rgb[(static_cast<std::size_t>(y) * width + x) * 3 + static_cast<std::size_t>(c)] /
              255.0);
    ++frames_;
  }
  FeatureStats stats() {
    FeatureStats s;
    for (int c = 0; c < 3; ++c) {
      const auto one = vector_stats(values_[c], static_cast<std::int64_t>(values_[c].size()), 1);
      s.min.push_back(one.min[0]);
      s.max.push_back(one.max[0]);
      s.mean.push_back(one.mean[0]);
      s.std.push_back(one.std[0]);
      for (int q = 0; q < 5; ++q)
        stat_of(s, q).push_back(stat_of(const_cast<FeatureStats&>(one), q)[0]);
    }
    s.count = frames_;
    return s;
  }

 private:
  std::vector<double> values_[3];
  std::int64_t frames_ = 0;
};

struct SourceEpisode {
  fs::path file;
  std::int64_t ticks = 0;
  std::string task, sim_task;  // the task's text; the simulation's task (peg_insertion)
  json extras;                 // seed, stage, max_stage, success (what the episode says of itself)
};

// A list column of float32 (or float64) values, a row at a time.
struct ListColumn {
  parquet::Column column;
  parquet::ColumnValues values;
  explicit ListColumn(std::string name, parquet::Physical type = parquet::Physical::kFloat) {
    column = {std::move(name), type, false, true};
    values.offsets.push_back(0);
  }
  void add_row(const double* v, int n, bool as_float) {
    for (int i = 0; i < n; ++i)
      values.reals.push_back(as_float ? static_cast<double>(static_cast<float>(v[i])) : v[i]);
    values.offsets.push_back(static_cast<std::int64_t>(values.reals.size()));
  }
  void add_ints(const std::vector<std::int64_t>& v) {
    values.ints.insert(values.ints.end(), v.begin(), v.end());
    values.offsets.push_back(static_cast<std::int64_t>(values.ints.size()));
  }
  void add_texts(const std::vector<std::string>& v) {
    values.texts.insert(values.texts.end(), v.begin(), v.end());
    values.offsets.push_back(static_cast<std::int64_t>(values.texts.size()));
  }
};

struct ScalarColumn {
  parquet::Column column;
  parquet::ColumnValues values;
  ScalarColumn(std::string name, parquet::Physical type, bool utf8 = false) {
    column = {std::move(name), type, utf8, false};
  }
};

// The data features of one file being filled, with the row group of each episode.
struct DataFile {
  std::vector<ListColumn> lists;  // state, velocity, action, ours
  ScalarColumn timestamp{"timestamp", parquet::Physical::kFloat};
  ScalarColumn frame_index{"frame_index", parquet::Physical::kInt64};
  ScalarColumn episode_index{"episode_index", parquet::Physical::kInt64};
  ScalarColumn index{"index", parquet::Physical::kInt64};
  ScalarColumn task_index{"task_index", parquet::Physical::kInt64};
  std::vector<std::int64_t> row_groups;
  std::int64_t rows = 0, bytes = 0;  // bytes: uncompressed, the estimate LeRobot rolls over on
};

struct VectorFeature {
  std::string name, source;  // the LeRobot key and the HDF5 dataset
  int dim = 0;
  std::vector<std::string> names;
};

void write_json_file(const fs::path& path, const json& j) {
  std::ofstream f(path);
  f << j.dump(4) << "\n";
  f.close();
  if (!f) throw ConfigError(path.string() + ": could not be written (disk full?)");
}

parquet::Table table_of(std::vector<parquet::Column> cols, std::vector<parquet::ColumnValues> vals,
                        std::int64_t rows) {
  parquet::Table t;
  t.columns = std::move(cols);
  t.values = std::move(vals);
  t.rows = rows;
  return t;
}

// pandas' metadata that makes `task` the index of meta/tasks.parquet (rule 6), in the form
// pyarrow writes it.
std::string pandas_tasks_metadata() {
  json m = {{"index_columns", {"task"}},
            {"column_indexes",
             {{{"name", nullptr},
               {"field_name", nullptr},
               {"pandas_type", "unicode"},
               {"numpy_type", "object"},
               {"metadata", {{"encoding", "UTF-8"}}}}}},
            {"columns",
             {{{"name", "task_index"},
               {"field_name", "task_index"},
               {"pandas_type", "int64"},
               {"numpy_type", "int64"},
               {"metadata", nullptr}},
              {{"name", "task"},
               {"field_name", "task"},
               {"pandas_type", "unicode"},
               {"numpy_type", "object"},
               {"metadata", nullptr}}}},
            {"creator", {{"library", "avaloha"}, {"version", "1"}}},
            {"pandas_version", "2.2.3"}};
  return m.dump();
}

}  // namespace

FeatureStats vector_stats(const std::vector<double>& values, std::int64_t rows, int dim) {
  FeatureStats s;
  s.count = rows;
  std::vector<double> column(static_cast<std::size_t>(rows));
  for (int d = 0; d < dim; ++d) {
    double sum = 0, sq = 0;
    for (std::int64_t r = 0; r < rows; ++r) {
      const double v = values[static_cast<std::size_t>(r * dim + d)];
      column[static_cast<std::size_t>(r)] = v;
      sum += v;
      sq += v * v;
    }
    const double n = std::max<double>(1.0, static_cast<double>(rows));
    const double mean = sum / n;
    std::sort(column.begin(), column.end());
    s.min.push_back(rows ? column.front() : 0.0);
    s.max.push_back(rows ? column.back() : 0.0);
    s.mean.push_back(mean);
    s.std.push_back(std::sqrt(std::max(0.0, sq / n - mean * mean)));
    for (int q = 0; q < 5; ++q)
      stat_of(s, q).push_back(rows < 2 ? mean : quantile(column, kQuantileAt[q]));
  }
  return s;
}

FeatureStats aggregate_stats(const std::vector<FeatureStats>& parts) {
  FeatureStats s;
  if (parts.empty()) return s;
  const std::size_t dim = parts[0].mean.size();
  s = parts[0];
  for (std::size_t d = 0; d < dim; ++d) {
    double total = 0, mean = 0;
    for (const auto& p : parts)
      total += static_cast<double>(p.count);
    for (const auto& p : parts)
      mean += p.mean[d] * static_cast<double>(p.count) / std::max(1.0, total);
    double var = 0;
    for (const auto& p : parts)
      var += (p.std[d] * p.std[d] + (p.mean[d] - mean) * (p.mean[d] - mean)) *
             static_cast<double>(p.count) / std::max(1.0, total);
    s.mean[d] = mean;
    s.std[d] = std::sqrt(var);
    for (const auto& p : parts) {
      s.min[d] = std::min(s.min[d], p.min[d]);
      s.max[d] = std::max(s.max[d], p.max[d]);
      for (int q = 0; q < 5; ++q) {
        double& mine = stat_of(s, q)[d];
        const double theirs = stat_of(const_cast<FeatureStats&>(p), q)[d];
        mine = kQuantileAt[q] <= 0.5 ? std::min(mine, theirs) : std::max(mine, theirs);
      }
    }
  }
  s.count = 0;
  for (const auto& p : parts)
    s.count += p.count;
  return s;
}

json stats_json(const FeatureStats& s, bool image) {
  auto shape = [&](const std::vector<double>& v) {
    if (!image) return json(v);
    json out = json::array();
    for (double x : v)
      out.push_back(json::array({json::array({x})}));
    return out;
  };
  json j = {{"min", shape(s.min)},
            {"max", shape(s.max)},
            {"mean", shape(s.mean)},
            {"std", shape(s.std)},
            {"count", json::array({s.count})}};
  for (int q = 0; q < 5; ++q)
    j[kQuantiles[q]] = shape(stat_of(const_cast<FeatureStats&>(s), q));
  return j;
}

json LeRobotExportReport::to_json() const {
  return {{"out", out},
          {"episodes", episodes},
          {"frames", frames},
          {"tasks", tasks},
          {"fps", fps},
          {"cameras", cameras},
          {"features", features},
          {"data_files", data_files},
          {"video_files", video_files},
          {"seconds", seconds},
          {"interrupted", interrupted},
          {"restarted", restarted}};
}

LeRobotExportReport export_lerobot(
    const LeRobotExportRequest& rq,
    const std::function<void(const LeRobotExportProgress&)>& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  LeRobotExportReport rep;
  rep.out = rq.out;
  if (rq.from.empty() || !fs::is_directory(rq.from))
    throw ConfigError("--from " + rq.from + ": not a folder of episodes");
  if (rq.out.empty()) throw ConfigError("--out: name the dataset folder to create");
  const fs::path out = fs::absolute(rq.out).lexically_normal();
  if (fs::exists(out))
    throw ConfigError("--out " + rq.out +
                      " exists: an export never writes into a folder that is there; give a "
                      "new one, or move that one away");
  if (rq.data_file_mb < 1 || rq.video_file_mb < 1 || rq.chunk_size < 1)
    throw ConfigError("file sizes and the chunk size must be at least 1");

  std::vector<fs::path> files;
  try {
    files = host::list_episode_files(rq.from);
  } catch (const std::exception& e) {
    throw ConfigError(e.what());
  }
  if (files.empty())
    throw ConfigError("--from " + rq.from +
                      ": no episode_*.hdf5 in it (record some with avaloha collect)");

  // The first episode sets the robot, the rate and the cameras; every other must match.
  int joints = 0, fps = 0, sim_dim = 0;
  std::vector<std::string> joint_names, cameras;
  std::map<std::string, std::pair<int, int>> sizes;  // camera -> width, height
  std::vector<SourceEpisode> episodes;
  std::vector<std::string> tasks;
  std::int64_t total_frames = 0;
  for (const auto& f : files) {
    try {
      host::EpisodeReader r(f.string());
      SourceEpisode e;
      e.file = f;
      e.ticks = r.ticks();
      const double rate = r.number_attribute("fps", 0);
      if (episodes.empty()) {
        joints = r.joints();
        fps = static_cast<int>(std::lround(rate));
        joint_names = r.text_list_attribute("joint_names");
        cameras = r.cameras();
        for (const auto& c : cameras) {
          std::vector<std::uint8_t> rgb;
          int w = 0, h = 0;
          r.frame(c, 0, rgb, w, h);
          sizes[c] = {w, h};
          if (w % 2 || h % 2)
            throw ConfigError(f.string() + ": camera " + c + " is " + std::to_string(w) + "x" +
                              std::to_string(h) + "; videos need an even width and height");
        }
        std::int64_t rows = 0;
        int cols = 0;
        try {
          r.matrix("observations/all_qpos", rows, cols);
          sim_dim = cols;
        } catch (const std::exception&) {
          sim_dim = 0;
        }
        if (!(rate > 0) || std::abs(rate - fps) > 1e-9)
          throw ConfigError(f.string() + ": its rate " + std::to_string(rate) +
                            " fps is not a whole number, which LeRobot's info.json needs");
      } else {
        if (r.joints() != joints)
          throw ConfigError(f.string() + " has " + std::to_string(r.joints()) + " joints, " +
                            files[0].string() + " " + std::to_string(joints) +
                            ": one dataset holds one robot");
        if (std::abs(rate - fps) > 1e-9)
          throw ConfigError(f.string() + " runs at " + std::to_string(rate) + " fps, " +
                            files[0].string() + " at " + std::to_string(fps) +
                            ": one dataset has one rate");
        if (r.cameras() != cameras)
          throw ConfigError(f.string() + " has other cameras than " + files[0].string() +
                            ": one dataset has one set of cameras");
      }
      if (e.ticks < 1) throw ConfigError(f.string() + ": an episode without ticks");
      e.sim_task = r.text_attribute("task");
      e.task = rq.task.empty() ? e.sim_task : rq.task;
      if (e.task.empty())
        throw ConfigError(f.string() + " names no task: give one with --task \"...\"");
      if (std::find(tasks.begin(), tasks.end(), e.task) == tasks.end()) tasks.push_back(e.task);
      e.extras = {{"seed", static_cast<std::int64_t>(r.number_attribute("seed", -1))},
                  {"stage", static_cast<std::int64_t>(r.number_attribute("stage", -1))},
                  {"max_stage", static_cast<std::int64_t>(r.number_attribute("max_stage", -1))},
                  {"success", static_cast<std::int64_t>(r.number_attribute("success", -1))}};
      total_frames += e.ticks;
      episodes.push_back(std::move(e));
    } catch (const ConfigError&) {
      throw;
    } catch (const std::exception& e) {
      throw ConfigError(e.what());
    }
  }
  if (joint_names.size() != static_cast<std::size_t>(joints)) joint_names.clear();

  std::vector<VectorFeature> vectors = {
      {"observation.state", "observations/qpos", joints, joint_names},
      {"observation.velocity", "observations/qvel", joints, joint_names},
      {"action", "action", joints, joint_names}};
  if (sim_dim > 0) vectors.push_back({"avaloha.sim_state", "observations/all_qpos", sim_dim, {}});

  // The partial folder: locked first, so a second export of the same OUT waits its turn and
  // never clears this one's work; what an interrupted one left is cleared.
  const fs::path partial = out.string() + ".partial";
  fs::create_directories(partial);
  const FolderLock lock(partial, ".export.lock", "exported into");
  for (const auto& e : fs::directory_iterator(partial))
    if (e.path().filename() != ".export.lock") {
      fs::remove_all(e.path());
      rep.restarted = true;
    }
  auto cleanup = [&] {
    std::error_code ec;
    fs::remove_all(partial, ec);
  };
  // Whatever fails below takes the partial folder with it, and says what failed in one line.
  auto guarded = [&](auto&& body) {
    try {
      body();
    } catch (const ConfigError&) {
      cleanup();
      throw;
    } catch (const std::exception& ex) {
      cleanup();
      throw ConfigError(std::string(ex.what()));
    }
  };

  const std::int64_t data_cap = static_cast<std::int64_t>(rq.data_file_mb) * 1024 * 1024;
  const std::int64_t video_cap = static_cast<std::int64_t>(rq.video_file_mb) * 1024 * 1024;

  // Data files.
  auto new_data_file = [&] {
    auto d = std::make_unique<DataFile>();
    for (const auto& v : vectors)
      d->lists.emplace_back(v.name);
    return d;
  };
  std::unique_ptr<DataFile> data = new_data_file();
  FileIndex data_at;
  auto flush_data = [&] {
    if (data->rows == 0) return;
    std::vector<parquet::Column> cols;
    std::vector<parquet::ColumnValues> vals;
    for (auto& l : data->lists) {
      cols.push_back(l.column);
      vals.push_back(std::move(l.values));
    }
    for (ScalarColumn* s : {&data->timestamp, &data->frame_index, &data->episode_index,
                            &data->index, &data->task_index}) {
      cols.push_back(s->column);
      vals.push_back(std::move(s->values));
    }
    parquet::WriteOptions o;
    o.codec = parquet::Codec::kSnappy;  // as LeRobot's writer
    o.dictionary = true;
    o.row_groups = data->row_groups;  // one a episode
    const fs::path path = partial / "data" / (chunk_file(data_at.chunk, data_at.file) + ".parquet");
    fs::create_directories(path.parent_path());
    parquet::write_file(path.string(), table_of(std::move(cols), std::move(vals), data->rows), o);
    ++rep.data_files;
    data = new_data_file();
    data_at.advance(rq.chunk_size);
  };

  // Video files, per camera.
  struct CameraFile {
    std::unique_ptr<Mp4Writer> writer;
    FileIndex at;
    std::int64_t frames = 0;  // in the open file
    int episodes = 0;
  };
  std::map<std::string, CameraFile> video;
  auto open_video = [&](const std::string& cam) {
    CameraFile& v = video[cam];
    const fs::path path = partial / "videos" / ("observation.images." + cam) /
                          (chunk_file(v.at.chunk, v.at.file) + ".mp4");
    fs::create_directories(path.parent_path());
    try {
      v.writer = std::make_unique<Mp4Writer>(path.string(), sizes[cam].first, sizes[cam].second,
                                             fps, rq.video);
    } catch (const VideoError& e) {
      throw ConfigError(e.what());
    }
    v.frames = 0;
    v.episodes = 0;
  };
  auto close_video = [&](const std::string& cam) {
    CameraFile& v = video[cam];
    if (!v.writer) return;
    v.writer->finish();
    v.writer.reset();
    ++rep.video_files;
    v.at.advance(rq.chunk_size);
  };

  // Episode rows (meta/episodes), built column by column.
  std::vector<std::pair<std::string, std::vector<std::int64_t>>> ep_ints;
  auto ep_int = [&](const std::string& name, std::int64_t v) {
    for (auto& [n, col] : ep_ints)
      if (n == name) return col.push_back(v);
    ep_ints.push_back({name, {v}});
  };
  std::vector<std::pair<std::string, std::vector<double>>> ep_reals;
  auto ep_real = [&](const std::string& name, double v) {
    for (auto& [n, col] : ep_reals)
      if (n == name) return col.push_back(v);
    ep_reals.push_back({name, {v}});
  };
  ListColumn ep_tasks("tasks", parquet::Physical::kByteArray);
  ep_tasks.column.utf8 = true;
  ScalarColumn ep_source("avaloha/source", parquet::Physical::kByteArray, true);
  ScalarColumn ep_sim_task("avaloha/task", parquet::Physical::kByteArray, true);
  std::map<std::string, std::vector<FeatureStats>> per_episode;  // feature -> each episode's
  std::vector<std::string> stat_order;
  std::map<std::string, std::unique_ptr<ListColumn>> stat_cols;  // "stats/f/s" -> column
  std::vector<std::string> stat_col_order;
  auto add_stats = [&](const std::string& feature, const FeatureStats& s, bool image) {
    if (!per_episode.count(feature)) stat_order.push_back(feature);
    per_episode[feature].push_back(s);
    auto put = [&](const std::string& stat, const std::vector<double>& v) {
      const std::string key = "stats/" + feature + "/" + stat;
      auto& c = stat_cols[key];
      if (!c) {
        c = std::make_unique<ListColumn>(key, parquet::Physical::kDouble);
        if (image) {
          // An image's per channel, nested 3x1x1 as LeRobot stores it.
          c->column.depth = 3;
          c->values.inner = {{0}, {0}};
        }
        stat_col_order.push_back(key);
      }
      if (!image) return c->add_row(v.data(), static_cast<int>(v.size()), false);
      auto& in = c->values.inner;
      for (double x : v) {
        c->values.reals.push_back(x);
        in[1].push_back(static_cast<std::int64_t>(c->values.reals.size()));
        in[0].push_back(static_cast<std::int64_t>(in[1].size()) - 1);
      }
      c->values.offsets.push_back(static_cast<std::int64_t>(in[0].size()) - 1);
    };
    put("min", s.min);
    put("max", s.max);
    put("mean", s.mean);
    put("std", s.std);
    const std::string ckey = "stats/" + feature + "/count";
    auto& c = stat_cols[ckey];
    if (!c) {
      c = std::make_unique<ListColumn>(ckey, parquet::Physical::kInt64);
      stat_col_order.push_back(ckey);
    }
    c->add_ints({s.count});
    for (int q = 0; q < 5; ++q)
      put(kQuantiles[q], stat_of(const_cast<FeatureStats&>(s), q));
  };

  std::int64_t index = 0;
  for (std::size_t ei = 0; ei < episodes.size(); ++ei) {
    if (rq.stop && rq.stop->load()) {
      for (auto& [cam, v] : video)
        v.writer.reset();
      cleanup();
      rep.interrupted = true;
      rep.episodes = static_cast<int>(ei);
      rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      return rep;
    }
    const SourceEpisode& src = episodes[ei];
    const std::int64_t n = src.ticks;
    const auto e = static_cast<std::int64_t>(ei);
    const std::int64_t task_index = std::find(tasks.begin(), tasks.end(), src.task) - tasks.begin();
    guarded([&] {
      host::EpisodeReader r(src.file.string());
      // Data: one row group per episode, in a file of its own once this file would pass the cap
      // (an episode is never split; a file's first episode is always taken).
      const std::int64_t row_bytes =
          4 * (3 * joints + sim_dim + 1) + 8 * 4;  // floats, the timestamp, four int64s
      if (data->rows > 0 && data->bytes + row_bytes * n >= data_cap) flush_data();
      const FileIndex episode_data_at = data_at;
      for (std::size_t k = 0; k < vectors.size(); ++k) {
        std::int64_t rows = 0;
        int cols = 0;
        const auto m = r.matrix(vectors[k].source, rows, cols);
        if (rows != n || cols != vectors[k].dim)
          throw ConfigError(src.file.string() + ": " + vectors[k].source + " is " +
                            std::to_string(rows) + "x" + std::to_string(cols) + ", expected " +
                            std::to_string(n) + "x" + std::to_string(vectors[k].dim));
        std::vector<double> as_float(m.size());
        for (std::size_t i = 0; i < m.size(); ++i)
          as_float[i] = static_cast<float>(m[i]);
        for (std::int64_t t = 0; t < n; ++t)
          data->lists[k].add_row(&as_float[static_cast<std::size_t>(t * cols)], cols, true);
        add_stats(vectors[k].name, vector_stats(as_float, n, cols), false);
      }
      std::vector<double> ts(static_cast<std::size_t>(n)), fi(ts.size()), epi(ts.size()),
          gi(ts.size()), ti(ts.size());
      for (std::int64_t t = 0; t < n; ++t) {
        // Rule 3: frame_index / fps computed in double and stored as float32, as LeRobot does.
        const float stamp = static_cast<float>(static_cast<double>(t) / fps);
        data->timestamp.values.reals.push_back(stamp);
        data->frame_index.values.ints.push_back(t);
        data->episode_index.values.ints.push_back(e);
        data->index.values.ints.push_back(index + t);
        data->task_index.values.ints.push_back(task_index);
        const auto i = static_cast<std::size_t>(t);
        ts[i] = stamp;
        fi[i] = static_cast<double>(t);
        epi[i] = static_cast<double>(e);
        gi[i] = static_cast<double>(index + t);
        ti[i] = static_cast<double>(task_index);
      }
      data->rows += n;
      data->bytes += row_bytes * n;
      data->row_groups.push_back(n);

      // Cameras: the episode's frames go on its camera's open stream (rule 7: frame k at
      // from_timestamp + k / fps), a new file once this one has reached its cap.
      const auto samples = sample_indices(n);
      for (const auto& cam : cameras) {
        CameraFile& v = video[cam];
        if (v.writer && v.episodes > 0 && v.writer->bytes() >= video_cap) close_video(cam);
        if (!v.writer) open_video(cam);
        const double from = static_cast<double>(v.frames) / fps;
        ImageStats is;
        std::vector<std::uint8_t> rgb;
        int w = 0, h = 0;
        std::size_t next_sample = 0;
        for (std::int64_t t = 0; t < n; ++t) {
          r.frame(cam, t, rgb, w, h);
          if (w != sizes[cam].first || h != sizes[cam].second)
            throw ConfigError(src.file.string() + ": camera " + cam + " changes size at tick " +
                              std::to_string(t));
          v.writer->add(rgb.data());
          if (next_sample < samples.size() && samples[next_sample] == t) {
            is.add(rgb, w, h);
            while (next_sample < samples.size() && samples[next_sample] == t)
              ++next_sample;
          }
        }
        v.frames += n;
        ++v.episodes;
        const std::string key = "videos/observation.images." + cam + "/";
        ep_int(key + "chunk_index", v.at.chunk);
        ep_int(key + "file_index", v.at.file);
        ep_real(key + "from_timestamp", from);
        ep_real(key + "to_timestamp", from + static_cast<double>(n) / fps);
        add_stats("observation.images." + cam, is.stats(), true);
      }
      add_stats("timestamp", vector_stats(ts, n, 1), false);
      add_stats("frame_index", vector_stats(fi, n, 1), false);
      add_stats("episode_index", vector_stats(epi, n, 1), false);
      add_stats("index", vector_stats(gi, n, 1), false);
      add_stats("task_index", vector_stats(ti, n, 1), false);

      ep_int("episode_index", e);
      ep_tasks.add_texts({src.task});
      ep_int("length", n);
      ep_int("data/chunk_index", episode_data_at.chunk);
      ep_int("data/file_index", episode_data_at.file);
      ep_int("dataset_from_index", index);
      ep_int("dataset_to_index", index + n);
      ep_int("meta/episodes/chunk_index", 0);
      ep_int("meta/episodes/file_index", 0);
      for (const auto& [k, v] : src.extras.items())
        ep_int("avaloha/" + k, v.get<std::int64_t>());
      ep_source.values.texts.push_back(src.file.filename().string());
      ep_sim_task.values.texts.push_back(src.sim_task);
    });
    index += n;
    rep.frames = index;
    if (progress) {
      LeRobotExportProgress p;
      p.episode = static_cast<int>(ei + 1);
      p.episodes = static_cast<int>(episodes.size());
      p.frames = index;
      p.total_frames = total_frames;
      p.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      p.left_s = p.elapsed_s * static_cast<double>(total_frames - index) /
                 static_cast<double>(std::max<std::int64_t>(1, index));
      progress(p);
    }
  }

  guarded([&] {
    flush_data();
    for (const auto& cam : cameras)
      close_video(cam);

    // meta/episodes: one file (our episodes' rows are small), row i = episode i (rule 5).
    std::vector<parquet::Column> cols;
    std::vector<parquet::ColumnValues> vals;
    auto add_int_col = [&](const std::string& name) {
      for (auto& [n, col] : ep_ints)
        if (n == name) {
          cols.push_back({name, parquet::Physical::kInt64, false, false});
          parquet::ColumnValues v;
          v.ints = col;
          vals.push_back(std::move(v));
        }
    };
    add_int_col("episode_index");
    cols.push_back(ep_tasks.column);
    vals.push_back(ep_tasks.values);
    for (const char* name : {"length", "data/chunk_index", "data/file_index", "dataset_from_index",
                             "dataset_to_index"})
      add_int_col(name);
    for (const auto& cam : cameras) {
      const std::string key = "videos/observation.images." + cam + "/";
      add_int_col(key + "chunk_index");
      add_int_col(key + "file_index");
      for (const char* s : {"from_timestamp", "to_timestamp"})
        for (auto& [n, col] : ep_reals)
          if (n == key + s) {
            cols.push_back({n, parquet::Physical::kDouble, false, false});
            parquet::ColumnValues v;
            v.reals = col;
            vals.push_back(std::move(v));
          }
    }
    add_int_col("meta/episodes/chunk_index");
    add_int_col("meta/episodes/file_index");
    for (const auto& key : stat_col_order) {
      cols.push_back(stat_cols[key]->column);
      vals.push_back(stat_cols[key]->values);
    }
    for (const char* k : {"seed", "stage", "max_stage", "success"})
      add_int_col(std::string("avaloha/") + k);
    cols.push_back(ep_source.column);
    vals.push_back(ep_source.values);
    cols.push_back(ep_sim_task.column);
    vals.push_back(ep_sim_task.values);
    parquet::WriteOptions o;
    o.codec = parquet::Codec::kSnappy;
    o.dictionary = true;
    fs::create_directories(partial / "meta" / "episodes" / "chunk-000");
    parquet::write_file(
        (partial / "meta" / "episodes" / "chunk-000" / "file-000.parquet").string(),
        table_of(std::move(cols), std::move(vals), static_cast<std::int64_t>(episodes.size())), o);

    // meta/tasks.parquet: task_index, then the task (the index, last, as pyarrow puts it).
    {
      std::vector<parquet::Column> tc = {{"task_index", parquet::Physical::kInt64, false, false},
                                         {"task", parquet::Physical::kByteArray, true, false}};
      std::vector<parquet::ColumnValues> tv(2);
      for (std::size_t i = 0; i < tasks.size(); ++i) {
        tv[0].ints.push_back(static_cast<std::int64_t>(i));
        tv[1].texts.push_back(tasks[i]);
      }
      auto t = table_of(std::move(tc), std::move(tv), static_cast<std::int64_t>(tasks.size()));
      t.metadata.push_back({"pandas", pandas_tasks_metadata()});
      parquet::write_file((partial / "meta" / "tasks.parquet").string(), t, o);
    }

    // meta/stats.json: every feature's episodes folded (rule 8).
    json stats = json::object();
    for (const auto& f : stat_order)
      stats[f] =
          stats_json(aggregate_stats(per_episode[f]), f.rfind("observation.images.", 0) == 0);
    write_json_file(partial / "meta" / "stats.json", stats);

    // meta/info.json (rule 1).
    // Insertion order kept: LeRobot takes a policy's cameras in info.json's order, and appends
    // the five defaults after the dataset's own features.
    using ojson = nlohmann::ordered_json;
    ojson features = ojson::object();
    for (const auto& v : vectors)
      features[v.name] = {{"dtype", "float32"},
                          {"shape", {v.dim}},
                          {"names", v.names.empty() ? ojson(nullptr) : ojson(v.names)}};
    for (const auto& cam : cameras) {
      const auto [w, h] = sizes[cam];
      features["observation.images." + cam] = {
          {"dtype", "video"},
          {"shape", {h, w, 3}},
          {"names", {"height", "width", "channels"}},
          {"info",
           {{"video.height", h},
            {"video.width", w},
            {"video.codec", video_codec_name(rq.video.codec)},
            {"video.pix_fmt", "yuv420p"},
            {"video.fps", fps},
            {"video.channels", 3},
            {"has_audio", false},
            {"video.g", rq.video.gop},
            {"video.crf", rq.video.crf},
            {"video.preset",
             rq.video.codec == VideoCodec::kAv1 ? ojson(rq.video.preset) : ojson(nullptr)},
            {"video.fast_decode", 0},
            {"video.video_backend", "pyav"},
            {"video.extra_options", ojson::object()},
            {"is_depth_map", false}}}};
    }
    features["timestamp"] = {{"dtype", "float32"}, {"shape", {1}}, {"names", nullptr}};
    for (const char* k : {"frame_index", "episode_index", "index", "task_index"})
      features[k] = {{"dtype", "int64"}, {"shape", {1}}, {"names", nullptr}};
    const auto n_eps = static_cast<std::int64_t>(episodes.size());
    ojson info = {{"codebase_version", "v3.0"},
                  {"robot_type", rq.robot_type},
                  {"total_episodes", n_eps},
                  {"total_frames", index},
                  {"total_tasks", static_cast<std::int64_t>(tasks.size())},
                  {"chunks_size", rq.chunk_size},
                  {"data_files_size_in_mb", rq.data_file_mb},
                  {"video_files_size_in_mb", rq.video_file_mb},
                  {"fps", fps},
                  {"splits", {{"train", "0:" + std::to_string(n_eps)}}},
                  {"data_path", kDataPath},
                  {"video_path", cameras.empty() ? ojson(nullptr) : ojson(kVideoPath)},
                  {"features", features}};
    std::ofstream f(partial / "meta" / "info.json");
    f << info.dump(4) << "\n";
    f.close();
    if (!f) throw ConfigError((partial / "meta" / "info.json").string() + ": could not be written");
  });
  // Whole: the lock file goes, the folder takes its name.
  std::error_code ec;
  fs::remove(partial / ".export.lock", ec);
  fs::rename(partial, out, ec);
  if (ec)
    throw ConfigError("could not rename " + partial.string() + " to " + out.string() + ": " +
                      ec.message());
  rep.episodes = static_cast<int>(episodes.size());
  rep.tasks = static_cast<int>(tasks.size());
  rep.fps = fps;
  rep.cameras = cameras;
  for (const auto& v : vectors)
    rep.features.push_back(v.name);
  for (const auto& cam : cameras)
    rep.features.push_back("observation.images." + cam);
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace avaloha::app
