// The shared pieces of a LeRobot v3.0 dataset (lerobot_format.hpp).
#include "lerobot_format.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>

#include "app/config_error.hpp"

namespace avaloha::app::lerobot {

using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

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

namespace {

// The value at sorted position `pos` of the values a histogram holds.
double value_at(const std::array<std::int64_t, 256>& h, std::int64_t pos) {
  std::int64_t seen = 0;
  for (int v = 0; v < 256; ++v) {
    seen += h[static_cast<std::size_t>(v)];
    if (pos < seen) return v / 255.0;
  }
  return 1.0;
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

fs::path temporary_beside(const fs::path& path) {
  return path.string() + ".tmp";
}

void move_into_place(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  fs::rename(from, to, ec);
  if (ec) throw ConfigError("could not move " + from.string() + " into place: " + ec.message());
}

}  // namespace

std::string chunk_file(int chunk, int file) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "chunk-%03d/file-%03d", chunk, file);
  return buf;
}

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

void ImageStats::add(const std::uint8_t* rgb, int width, int height) {
  const int side = std::max(width, height);
  const int step = side < 300 ? 1 : side / 150;
  for (int y = 0; y < height; y += step)
    for (int x = 0; x < width; x += step) {
      const std::uint8_t* p = rgb + (static_cast<std::size_t>(y) * width + x) * 3;
      ++hist_[0][p[0]];
      ++hist_[1][p[1]];
      ++hist_[2][p[2]];
    }
  ++frames_;
}

FeatureStats ImageStats::stats() const {
  FeatureStats s;
  for (const auto& h : hist_) {
    std::int64_t n = 0;
    double sum = 0, sq = 0;
    int lo = 255, hi = 0;
    for (int v = 0; v < 256; ++v) {
      const auto c = h[static_cast<std::size_t>(v)];
      if (c == 0) continue;
      n += c;
      const double x = v / 255.0;
      sum += static_cast<double>(c) * x;
      sq += static_cast<double>(c) * x * x;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    const double mean = n ? sum / static_cast<double>(n) : 0.0;
    s.min.push_back(n ? lo / 255.0 : 0.0);
    s.max.push_back(n ? hi / 255.0 : 0.0);
    s.mean.push_back(mean);
    s.std.push_back(std::sqrt(std::max(0.0, n ? sq / static_cast<double>(n) - mean * mean : 0.0)));
    for (int q = 0; q < 5; ++q) {
      // Linear interpolation between the sorted values, as numpy's quantile.
      double v = mean;
      if (n >= 2) {
        const double pos = kQuantileAt[q] * static_cast<double>(n - 1);
        const auto at = static_cast<std::int64_t>(std::floor(pos));
        const double a = value_at(h, at), b = value_at(h, std::min(n - 1, at + 1));
        v = a + (pos - static_cast<double>(at)) * (b - a);
      }
      stat_of(s, q).push_back(v);
    }
  }
  s.count = frames_;
  return s;
}

ListColumn::ListColumn(std::string name, parquet::Physical type) {
  column = {std::move(name), type, false, true};
  values.offsets.push_back(0);
}
void ListColumn::add_row(const double* v, int n, bool as_float) {
  for (int i = 0; i < n; ++i)
    values.reals.push_back(as_float ? static_cast<double>(static_cast<float>(v[i])) : v[i]);
  values.offsets.push_back(static_cast<std::int64_t>(values.reals.size()));
}
void ListColumn::add_ints(const std::vector<std::int64_t>& v) {
  values.ints.insert(values.ints.end(), v.begin(), v.end());
  values.offsets.push_back(static_cast<std::int64_t>(values.ints.size()));
}
void ListColumn::add_texts(const std::vector<std::string>& v) {
  values.texts.insert(values.texts.end(), v.begin(), v.end());
  values.offsets.push_back(static_cast<std::int64_t>(values.texts.size()));
}

DataFile::DataFile(const std::vector<VectorFeature>& features) {
  for (const auto& v : features)
    lists.emplace_back(v.name);
}

void DataFile::add_episode(const std::vector<std::vector<double>>& values,
                           const std::vector<VectorFeature>& features, std::int64_t n,
                           std::int64_t e, std::int64_t first, std::int64_t task, int fps,
                           std::vector<std::pair<std::string, FeatureStats>>& stats) {
  for (std::size_t k = 0; k < features.size(); ++k) {
    const int cols = features[k].dim;
    for (std::int64_t t = 0; t < n; ++t)
      lists[k].add_row(&values[k][static_cast<std::size_t>(t * cols)], cols, true);
    stats.emplace_back(features[k].name, vector_stats(values[k], n, cols));
  }
  std::vector<double> ts(static_cast<std::size_t>(n)), fi(ts.size()), epi(ts.size()), gi(ts.size()),
      ti(ts.size());
  for (std::int64_t t = 0; t < n; ++t) {
    // Rule 3: frame_index / fps computed in double and stored as float32, as LeRobot does.
    const float stamp = static_cast<float>(static_cast<double>(t) / fps);
    timestamp.values.reals.push_back(stamp);
    frame_index.values.ints.push_back(t);
    episode_index.values.ints.push_back(e);
    index.values.ints.push_back(first + t);
    task_index.values.ints.push_back(task);
    const auto i = static_cast<std::size_t>(t);
    ts[i] = stamp;
    fi[i] = static_cast<double>(t);
    epi[i] = static_cast<double>(e);
    gi[i] = static_cast<double>(first + t);
    ti[i] = static_cast<double>(task);
  }
  stats.emplace_back("timestamp", vector_stats(ts, n, 1));
  stats.emplace_back("frame_index", vector_stats(fi, n, 1));
  stats.emplace_back("episode_index", vector_stats(epi, n, 1));
  stats.emplace_back("index", vector_stats(gi, n, 1));
  stats.emplace_back("task_index", vector_stats(ti, n, 1));
  int floats = 1;
  for (const auto& f : features)
    floats += f.dim;
  const std::int64_t row_bytes = 4 * floats + 8 * 4;  // floats, the timestamp, four int64s
  rows += n;
  bytes += row_bytes * n;
  row_groups.push_back(n);
}

void DataFile::write(const fs::path& path, bool atomic) {
  parquet::Table t;
  for (auto& l : lists) {
    t.columns.push_back(l.column);
    t.values.push_back(std::move(l.values));
  }
  for (ScalarColumn* s : {&timestamp, &frame_index, &episode_index, &index, &task_index}) {
    t.columns.push_back(s->column);
    t.values.push_back(std::move(s->values));
  }
  t.rows = rows;
  parquet::WriteOptions o = lerobot_write_options();
  o.row_groups = row_groups;  // one an episode
  fs::create_directories(path.parent_path());
  if (atomic)
    write_parquet_atomic(path, t, o);
  else
    parquet::write_file(path.string(), t, o);
}

void EpisodeTable::add_int(const std::string& name, std::int64_t v) {
  for (auto& [n, col] : ints_)
    if (n == name) return col.push_back(v);
  ints_.push_back({name, {v}});
}
void EpisodeTable::add_real(const std::string& name, double v) {
  for (auto& [n, col] : reals_)
    if (n == name) return col.push_back(v);
  reals_.push_back({name, {v}});
}
void EpisodeTable::add_text(const std::string& name, const std::string& v) {
  for (auto& [n, col] : texts_)
    if (n == name) return col.push_back(v);
  texts_.push_back({name, {v}});
}
void EpisodeTable::add_task(const std::string& task) {
  tasks_.column.utf8 = true;
  tasks_.add_texts({task});
}

void EpisodeTable::add_stats(const std::string& feature, const FeatureStats& s, bool image) {
  auto put = [&](const std::string& stat, const std::vector<double>& v) {
    const std::string key = "stats/" + feature + "/" + stat;
    auto& c = stat_cols_[key];
    if (!c) {
      c = std::make_unique<ListColumn>(key, parquet::Physical::kDouble);
      if (image) {
        // An image's per channel, nested 3x1x1 as LeRobot stores it.
        c->column.depth = 3;
        c->values.inner = {{0}, {0}};
      }
      stat_order_.push_back(key);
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
  auto& c = stat_cols_[ckey];
  if (!c) {
    c = std::make_unique<ListColumn>(ckey, parquet::Physical::kInt64);
    stat_order_.push_back(ckey);
  }
  c->add_ints({s.count});
  for (int q = 0; q < 5; ++q)
    put(kQuantiles[q], stat_of(const_cast<FeatureStats&>(s), q));
}

parquet::Table EpisodeTable::table(const std::vector<std::string>& cameras) const {
  parquet::Table t;
  auto add_int_col = [&](const std::string& name) {
    for (const auto& [n, col] : ints_)
      if (n == name) {
        t.columns.push_back({name, parquet::Physical::kInt64, false, false});
        parquet::ColumnValues v;
        v.ints = col;
        t.values.push_back(std::move(v));
      }
  };
  add_int_col("episode_index");
  t.columns.push_back(tasks_.column);
  t.values.push_back(tasks_.values);
  for (const char* name :
       {"length", "data/chunk_index", "data/file_index", "dataset_from_index", "dataset_to_index"})
    add_int_col(name);
  for (const auto& cam : cameras) {
    const std::string key = "videos/observation.images." + cam + "/";
    add_int_col(key + "chunk_index");
    add_int_col(key + "file_index");
    for (const char* s : {"from_timestamp", "to_timestamp"})
      for (const auto& [n, col] : reals_)
        if (n == key + s) {
          t.columns.push_back({n, parquet::Physical::kDouble, false, false});
          parquet::ColumnValues v;
          v.reals = col;
          t.values.push_back(std::move(v));
        }
  }
  add_int_col("meta/episodes/chunk_index");
  add_int_col("meta/episodes/file_index");
  for (const auto& key : stat_order_) {
    t.columns.push_back(stat_cols_.at(key)->column);
    t.values.push_back(stat_cols_.at(key)->values);
  }
  for (const char* k : {"seed", "stage", "max_stage", "success"})
    add_int_col(std::string("avaloha/") + k);
  for (const auto& [n, col] : texts_) {
    t.columns.push_back({n, parquet::Physical::kByteArray, true, false});
    parquet::ColumnValues v;
    v.texts = col;
    t.values.push_back(std::move(v));
  }
  t.rows = rows_;
  return t;
}

ojson info_json(const InfoSpec& s) {
  // Insertion order kept: LeRobot takes a policy's cameras in info.json's order, and appends
  // the five defaults after the dataset's own features.
  ojson features = ojson::object();
  for (const auto& v : s.vectors)
    features[v.name] = {{"dtype", "float32"},
                        {"shape", {v.dim}},
                        {"names", v.names.empty() ? ojson(nullptr) : ojson(v.names)}};
  for (const auto& cam : s.cameras) {
    const auto [w, h] = s.sizes.at(cam);
    features["observation.images." + cam] = {
        {"dtype", "video"},
        {"shape", {h, w, 3}},
        {"names", {"height", "width", "channels"}},
        {"info",
         {{"video.height", h},
          {"video.width", w},
          {"video.codec", video_codec_name(s.video.codec)},
          {"video.pix_fmt", "yuv420p"},
          {"video.fps", s.fps},
          {"video.channels", 3},
          {"has_audio", false},
          {"video.g", s.video.gop},
          {"video.crf", s.video.crf},
          {"video.preset",
           s.video.codec == VideoCodec::kAv1 ? ojson(s.video.preset) : ojson(nullptr)},
          {"video.fast_decode", 0},
          {"video.video_backend", "pyav"},
          {"video.extra_options", ojson::object()},
          {"is_depth_map", false}}}};
  }
  features["timestamp"] = {{"dtype", "float32"}, {"shape", {1}}, {"names", nullptr}};
  for (const char* k : {"frame_index", "episode_index", "index", "task_index"})
    features[k] = {{"dtype", "int64"}, {"shape", {1}}, {"names", nullptr}};
  return {{"codebase_version", "v3.0"},
          {"robot_type", s.robot_type},
          {"total_episodes", s.episodes},
          {"total_frames", s.frames},
          {"total_tasks", s.tasks},
          {"chunks_size", s.chunk_size},
          {"data_files_size_in_mb", s.data_file_mb},
          {"video_files_size_in_mb", s.video_file_mb},
          {"fps", s.fps},
          {"splits", {{"train", "0:" + std::to_string(s.episodes)}}},
          {"data_path", kDataPath},
          {"video_path", s.cameras.empty() ? ojson(nullptr) : ojson(kVideoPath)},
          {"features", features}};
}

parquet::WriteOptions lerobot_write_options() {
  parquet::WriteOptions o;
  o.codec = parquet::Codec::kSnappy;
  o.dictionary = true;
  return o;
}

void write_parquet_atomic(const fs::path& path, const parquet::Table& t,
                          const parquet::WriteOptions& o) {
  const fs::path tmp = temporary_beside(path);
  parquet::write_file(tmp.string(), t, o);
  move_into_place(tmp, path);
}

void write_tasks(const fs::path& path, const std::vector<std::string>& tasks, bool atomic) {
  parquet::Table t;
  t.columns = {{"task_index", parquet::Physical::kInt64, false, false},
               {"task", parquet::Physical::kByteArray, true, false}};
  t.values.resize(2);
  for (std::size_t i = 0; i < tasks.size(); ++i) {
    t.values[0].ints.push_back(static_cast<std::int64_t>(i));
    t.values[1].texts.push_back(tasks[i]);
  }
  t.rows = static_cast<std::int64_t>(tasks.size());
  t.metadata.push_back({"pandas", pandas_tasks_metadata()});
  if (atomic)
    write_parquet_atomic(path, t, lerobot_write_options());
  else
    parquet::write_file(path.string(), t, lerobot_write_options());
}

void write_json_file(const fs::path& path, const std::string& text, bool atomic) {
  const fs::path to = atomic ? temporary_beside(path) : path;
  std::ofstream f(to);
  f << text << "\n";
  f.close();
  if (!f) throw ConfigError(to.string() + ": could not be written (disk full?)");
  if (atomic) move_into_place(to, path);
}

FeatureStats stats_from_json(const json& j, const std::string& where) {
  FeatureStats s;
  auto flat = [&](const char* key) {
    std::vector<double> out;
    if (!j.contains(key) || !j[key].is_array())
      throw ConfigError(where + ": no \"" + key + "\" list");
    for (const auto& v : j[key]) {
      const json* x = &v;
      while (x->is_array() && x->size() == 1)  // an image's [[c]]
        x = &(*x)[0];
      if (!x->is_number()) throw ConfigError(where + ": \"" + key + "\" holds a non-number");
      out.push_back(x->get<double>());
    }
    return out;
  };
  s.min = flat("min");
  s.max = flat("max");
  s.mean = flat("mean");
  s.std = flat("std");
  for (int q = 0; q < 5; ++q)
    stat_of(s, q) = j.contains(kQuantiles[q]) ? flat(kQuantiles[q]) : s.mean;
  const auto count = flat("count");
  s.count = count.empty() ? 0 : static_cast<std::int64_t>(count[0]);
  const std::size_t n = s.mean.size();
  for (const auto* v : {&s.min, &s.max, &s.std, &s.q01, &s.q10, &s.q50, &s.q90, &s.q99})
    if (v->size() != n) throw ConfigError(where + ": its statistics have different sizes");
  return s;
}

}  // namespace avaloha::app::lerobot

namespace avaloha::app {

using lerobot::kQuantileAt;
using lerobot::kQuantiles;
using lerobot::stat_of;

namespace {
double quantile(std::vector<double>& sorted, double q) {
  const std::size_t n = sorted.size();
  if (n == 0) return 0;
  const double pos = q * static_cast<double>(n - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(n - 1, lo + 1);
  const double f = pos - static_cast<double>(lo);
  return sorted[lo] + f * (sorted[hi] - sorted[lo]);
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

nlohmann::json stats_json(const FeatureStats& s, bool image) {
  auto shape = [&](const std::vector<double>& v) {
    if (!image) return nlohmann::json(v);
    nlohmann::json out = nlohmann::json::array();
    for (double x : v)
      out.push_back(nlohmann::json::array({nlohmann::json::array({x})}));
    return out;
  };
  nlohmann::json j = {{"min", shape(s.min)},
                      {"max", shape(s.max)},
                      {"mean", shape(s.mean)},
                      {"std", shape(s.std)},
                      {"count", nlohmann::json::array({s.count})}};
  for (int q = 0; q < 5; ++q)
    j[kQuantiles[q]] = shape(stat_of(const_cast<FeatureStats&>(s), q));
  return j;
}

}  // namespace avaloha::app
