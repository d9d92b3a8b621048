// The pieces of a LeRobot v3.0 dataset that the export and the live recorder both write: file
// numbering, the list and scalar columns, per-episode statistics (images per channel), the
// meta/episodes rows, meta/tasks.parquet, meta/stats.json and meta/info.json.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "app/lerobot_export.hpp"
#include "parquet/parquet.hpp"

namespace avaloha::app::lerobot {

namespace fs = std::filesystem;

inline constexpr const char* kDataPath =
    "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
inline constexpr const char* kVideoPath =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

inline constexpr const char* kQuantiles[] = {"q01", "q10", "q50", "q90", "q99"};
inline constexpr double kQuantileAt[] = {0.01, 0.10, 0.50, 0.90, 0.99};
// The quantile q (0..4: q01 .. q99) of a FeatureStats.
std::vector<double>& stat_of(FeatureStats& s, int q);

std::string chunk_file(int chunk, int file);  // "chunk-000/file-003"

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
  bool operator<(const FileIndex& o) const {
    return chunk != o.chunk ? chunk < o.chunk : file < o.file;
  }
};

// LeRobot's sample_indices: about len^0.75 frames (100..10000, never more than the episode).
std::vector<std::int64_t> sample_indices(std::int64_t len);

// One episode's image statistics per channel in 0..1, from a histogram of the 8-bit values of
// each frame added, downsampled as LeRobot's auto_downsample_height_width does (by int(max side /
// 150) when a side is 300 or more): min, max, mean, std and the quantiles exactly as over the
// values themselves, in fixed memory. The count is the number of frames added.
class ImageStats {
 public:
  void add(const std::uint8_t* rgb, int width, int height);
  FeatureStats stats() const;

 private:
  std::array<std::array<std::int64_t, 256>, 3> hist_{};
  std::int64_t frames_ = 0;
};

// A list column of float32 (or float64, int64, text) values, a row at a time.
struct ListColumn {
  parquet::Column column;
  parquet::ColumnValues values;
  explicit ListColumn(std::string name, parquet::Physical type = parquet::Physical::kFloat);
  void add_row(const double* v, int n, bool as_float);
  void add_ints(const std::vector<std::int64_t>& v);
  void add_texts(const std::vector<std::string>& v);
};

struct ScalarColumn {
  parquet::Column column;
  parquet::ColumnValues values;
  ScalarColumn(std::string name, parquet::Physical type, bool utf8 = false) {
    column = {std::move(name), type, false, false};
    column.utf8 = utf8;
  }
};

// A non-video float feature: the LeRobot key, where our episode keeps it, its width and names.
struct VectorFeature {
  std::string name, source;
  int dim = 0;
  std::vector<std::string> names;
};

// The data features of one file being filled, with the row group of each episode.
struct DataFile {
  std::vector<ListColumn> lists;  // one per VectorFeature
  ScalarColumn timestamp{"timestamp", parquet::Physical::kFloat};
  ScalarColumn frame_index{"frame_index", parquet::Physical::kInt64};
  ScalarColumn episode_index{"episode_index", parquet::Physical::kInt64};
  ScalarColumn index{"index", parquet::Physical::kInt64};
  ScalarColumn task_index{"task_index", parquet::Physical::kInt64};
  std::vector<std::int64_t> row_groups;
  std::int64_t rows = 0, bytes = 0;  // bytes: uncompressed, the estimate LeRobot rolls over on
  explicit DataFile(const std::vector<VectorFeature>& features);
  // One episode's rows: `values[k]` is feature k's rows x dim (already float32-valued); the
  // five default columns are made here (rule 3) and their statistics added to `stats`.
  void add_episode(const std::vector<std::vector<double>>& values,
                   const std::vector<VectorFeature>& features, std::int64_t length,
                   std::int64_t episode, std::int64_t first_index, std::int64_t task, int fps,
                   std::vector<std::pair<std::string, FeatureStats>>& stats);
  // Writes the file (snappy, dictionary, a row group per episode) at `path`, through a
  // temporary name when `atomic`.
  void write(const fs::path& path, bool atomic);
};

// meta/episodes rows, column by column in LeRobot's order, the per-episode statistics included.
class EpisodeTable {
 public:
  void add_int(const std::string& name, std::int64_t v);
  void add_real(const std::string& name, double v);
  void add_task(const std::string& task);
  void add_text(const std::string& name, const std::string& v);  // ours: avaloha/source, ...
  void add_stats(const std::string& feature, const FeatureStats& s, bool image);
  std::int64_t rows() const { return rows_; }
  void end_row() { ++rows_; }
  // The table in LeRobot's column order (episode_index, tasks, length, data, videos of each
  // camera, meta/episodes, stats), then ours.
  parquet::Table table(const std::vector<std::string>& cameras) const;

 private:
  std::vector<std::pair<std::string, std::vector<std::int64_t>>> ints_;
  std::vector<std::pair<std::string, std::vector<double>>> reals_;
  std::vector<std::pair<std::string, std::vector<std::string>>> texts_;
  ListColumn tasks_{"tasks", parquet::Physical::kByteArray};
  std::map<std::string, std::unique_ptr<ListColumn>> stat_cols_;
  std::vector<std::string> stat_order_;
  std::int64_t rows_ = 0;
};

// What info.json says of the dataset's features and size.
struct InfoSpec {
  std::string robot_type = "avaloha";
  std::vector<VectorFeature> vectors;
  std::vector<std::string> cameras;
  std::map<std::string, std::pair<int, int>> sizes;  // camera -> width, height
  Mp4Options video;
  int fps = 0, chunk_size = 1000, data_file_mb = 100, video_file_mb = 200;
  std::int64_t episodes = 0, frames = 0, tasks = 0;
};
nlohmann::ordered_json info_json(const InfoSpec& s);

// meta/tasks.parquet: task_index, then the task, with the pandas index metadata (rule 6).
void write_tasks(const fs::path& path, const std::vector<std::string>& tasks, bool atomic);
// A JSON file (indent 4), through a temporary name when `atomic`. Throws ConfigError.
void write_json_file(const fs::path& path, const std::string& text, bool atomic);
// A Parquet file through a temporary name and a rename: never half a file under its name.
void write_parquet_atomic(const fs::path& path, const parquet::Table& t,
                          const parquet::WriteOptions& o);
parquet::WriteOptions lerobot_write_options();  // snappy and dictionary, as LeRobot's writer

// stats.json's form of FeatureStats back (the inverse of stats_json). Throws ConfigError.
FeatureStats stats_from_json(const nlohmann::json& j, const std::string& where);

}  // namespace avaloha::app::lerobot
