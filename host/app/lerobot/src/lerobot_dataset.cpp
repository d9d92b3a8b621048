// Reading a LeRobot v3.0 dataset's metadata, with every rule the loader depends on checked and
// named when broken.
#include "app/lerobot_dataset.hpp"

#include <algorithm>
#include <filesystem>

#include "app/config_error.hpp"
#include "app/lerobot_recovery.hpp"
#include "hal/json_file.hpp"
#include "parquet/parquet.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

std::vector<fs::path> sorted_parquet(const fs::path& dir) {
  // LeRobot's glob: exactly two levels below, sorted by path.
  std::vector<fs::path> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& chunk : fs::directory_iterator(dir))
    if (chunk.is_directory())
      for (const auto& f : fs::directory_iterator(chunk.path()))
        if (f.path().extension() == ".parquet") out.push_back(f.path());
  std::sort(out.begin(), out.end());
  return out;
}

std::string format_template(std::string t, const std::string& key, int chunk, int file) {
  auto put = [&](const std::string& field, const std::string& value) {
    for (std::size_t at; (at = t.find(field)) != std::string::npos;)
      t.replace(at, field.size(), value);
  };
  char c[16], f[16];
  std::snprintf(c, sizeof c, "%03d", chunk);
  std::snprintf(f, sizeof f, "%03d", file);
  put("{video_key}", key);
  put("{chunk_index:03d}", c);
  put("{file_index:03d}", f);
  return t;
}

const parquet::ColumnValues& column(const parquet::Table& t, const std::string& name,
                                    const std::string& where) {
  try {
    return t.values[t.index(name)];
  } catch (const parquet::ParquetError&) {
    throw ConfigError(where + ": no column '" + name + "'");
  }
}

}  // namespace

std::string LeRobotDataset::data_file(const LeRobotEpisode& e) const {
  return (fs::path(dir) / format_template(data_path, "", e.data_chunk, e.data_file)).string();
}

std::string LeRobotDataset::video_file(const LeRobotEpisode& e, const std::string& key) const {
  for (const auto& v : e.videos)
    if (v.key == key)
      return (fs::path(dir) / format_template(video_path, key, v.chunk, v.file)).string();
  return "";
}

json LeRobotDataset::to_json() const {
  json f = json::array();
  for (const auto& x : features)
    f.push_back({{"name", x.name}, {"dtype", x.dtype}, {"shape", x.shape}});
  json eps = json::array();
  for (const auto& e : episode_rows)
    eps.push_back({{"episode_index", e.index},
                   {"length", e.length},
                   {"from", e.from},
                   {"to", e.to},
                   {"tasks", e.tasks},
                   // What an avaloha recording or export says of itself (null elsewhere).
                   {"sim_task", e.sim_task.empty() ? json(nullptr) : json(e.sim_task)},
                   {"seed", e.seed >= 0 ? json(e.seed) : json(nullptr)},
                   {"stage", e.stage >= 0 ? json(e.stage) : json(nullptr)}});
  return {{"dir", dir},
          {"codebase_version", version},
          {"robot_type", robot_type},
          {"fps", fps},
          {"episodes", episodes},
          {"frames", frames},
          {"tasks", tasks},
          {"cameras", cameras},
          {"features", f},
          {"episode_rows", eps},
          {"stats", stats}};
}

LeRobotEpisodeData read_lerobot_episode(const LeRobotDataset& d, std::int64_t episode) {
  if (episode < 0 || episode >= static_cast<std::int64_t>(d.episode_rows.size()))
    throw ConfigError("--episode " + std::to_string(episode) + ": " + d.dir + " has episodes 0.." +
                      std::to_string(d.episode_rows.size() - 1));
  const LeRobotEpisode& e = d.episode_rows[static_cast<std::size_t>(episode)];
  const std::string file = d.data_file(e);
  LeRobotEpisodeData out;
  try {
    const auto t = parquet::read_file(file);
    const auto& ep = column(t, "episode_index", file).ints;
    // A vector feature of any numeric type (pyarrow writes flags as int or bool lists, states as
    // float or double): as doubles; text is named.
    auto take = [&](const std::string& name, std::vector<double>& into, int& dim) {
      const auto& c = column(t, name, file);
      const parquet::Column& info = t.columns[t.index(name)];
      if (!info.list)
        throw ConfigError(file + ": column '" + name + "' is not a list (a vector feature)");
      if (info.type == parquet::Physical::kByteArray)
        throw ConfigError(file + ": column '" + name + "' holds text, not numbers");
      const bool real =
          info.type == parquet::Physical::kFloat || info.type == parquet::Physical::kDouble;
      const std::size_t values = real ? c.reals.size() : c.ints.size();
      if (c.offsets.size() != ep.size() + 1)
        throw ConfigError(file + ": column '" + name + "' has other rows than episode_index");
      for (std::size_t r = 0; r < ep.size(); ++r) {
        if (ep[r] != episode) continue;
        const auto from = c.offsets[r], to = c.offsets[r + 1];
        if (from < 0 || to < from || static_cast<std::size_t>(to) > values)
          throw ConfigError(file + ": column '" + name + "' row " + std::to_string(r) +
                            " points past its values (damaged file)");
        const auto n = to - from;
        if (dim == 0) dim = static_cast<int>(n);
        if (n != dim)
          throw ConfigError(file + ": column '" + name + "' has rows of " + std::to_string(dim) +
                            " and " + std::to_string(n) + " values");
        if (real)
          into.insert(into.end(), c.reals.begin() + from, c.reals.begin() + to);
        else
          for (auto k = from; k < to; ++k)
            into.push_back(static_cast<double>(c.ints[static_cast<std::size_t>(k)]));
      }
    };
    take("action", out.action, out.action_dim);
    if (std::any_of(d.features.begin(), d.features.end(),
                    [](const LeRobotFeature& f) { return f.name == "observation.state"; }))
      take("observation.state", out.state, out.state_dim);
    if (std::any_of(d.features.begin(), d.features.end(),
                    [](const LeRobotFeature& f) { return f.name == "avaloha.intervention"; }))
      take("avaloha.intervention", out.intervention, out.intervention_dim);
  } catch (const parquet::ParquetError& ex) {
    throw ConfigError(ex.what());
  }
  out.length = out.action_dim ? static_cast<std::int64_t>(out.action.size()) / out.action_dim : 0;
  if (out.length != e.length)
    throw ConfigError(file + ": episode " + std::to_string(episode) + " has " +
                      std::to_string(out.length) + " rows, meta/episodes says " +
                      std::to_string(e.length));
  return out;
}

namespace {
LeRobotDataset read_checked(const std::string& dir_text);
}  // namespace

LeRobotDataset read_lerobot_dataset(const std::string& dir_text) {
  try {
    return read_checked(dir_text);
  } catch (const ConfigError& e) {
    // What a killed live recording leaves until the next recording or `avaloha recover`.
    if (fs::exists(fs::path(dir_text) / kLeRobotPending))
      throw ConfigError(std::string(e.what()) +
                        " (a recording was killed while saving an episode here: avaloha recover " +
                        dir_text + " puts it right)");
    throw;
  }
}

namespace {
LeRobotDataset read_checked(const std::string& dir_text) {
  LeRobotDataset d;
  d.dir = dir_text;
  const fs::path dir(dir_text);
  const fs::path info_path = dir / "meta" / "info.json";
  if (!fs::exists(info_path))
    throw ConfigError(dir_text + ": no meta/info.json (not a LeRobot v3.0 dataset)");
  json info;
  try {
    info = hal::read_json_file(info_path.string(), "dataset info");
  } catch (const std::exception& e) {
    throw ConfigError(e.what());
  }
  const std::string where = info_path.string();
  try {
    d.version = info.at("codebase_version").get<std::string>();
    d.fps = info.at("fps").get<int>();
    d.episodes = info.at("total_episodes").get<std::int64_t>();
    d.frames = info.at("total_frames").get<std::int64_t>();
    d.robot_type =
        info.value("robot_type", json()).is_string() ? info["robot_type"].get<std::string>() : "";
    d.data_path = info.value(
        "data_path", std::string("data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"));
    d.video_path =
        info.value("video_path", json()).is_string() ? info["video_path"].get<std::string>() : "";
    for (const auto& [name, f] : info.at("features").items()) {
      LeRobotFeature x;
      x.name = name;
      x.dtype = f.at("dtype").get<std::string>();
      x.shape = f.at("shape").get<std::vector<std::int64_t>>();
      if (x.dtype == "video") d.cameras.push_back(name);
      d.features.push_back(x);
    }
  } catch (const json::exception& e) {
    throw ConfigError(where + ": " + e.what() +
                      " (codebase_version, fps, total_episodes, "
                      "total_frames and features are needed)");
  }
  if (d.version.size() < 2 || d.version[0] != 'v' || std::atoi(d.version.c_str() + 1) < 3)
    throw ConfigError(where + ": codebase_version " + d.version +
                      ": only v3.0 datasets are read (convert older ones with LeRobot's "
                      "convert_dataset_v21_to_v30)");
  if (d.fps <= 0 || d.episodes <= 0 || d.frames <= 0)
    throw ConfigError(where + ": fps, total_episodes and total_frames must be > 0");
  if (!d.cameras.empty() && d.video_path.empty())
    throw ConfigError(where + ": video features but no video_path");

  // Tasks (rule 6): ordered by task_index, the task string the pandas index.
  const fs::path tasks_path = dir / "meta" / "tasks.parquet";
  try {
    const auto t = parquet::read_file(tasks_path.string());
    const auto& ti = column(t, "task_index", tasks_path.string()).ints;
    const auto& tx = column(t, "task", tasks_path.string()).texts;
    bool pandas = false;
    for (const auto& [k, v] : t.metadata)
      if (k == "pandas") {
        const auto m = json::parse(v, nullptr, false);
        pandas = m.is_object() && m.value("index_columns", json::array()) == json::array({"task"});
      }
    if (!pandas)
      throw ConfigError(tasks_path.string() +
                        ": no pandas metadata making 'task' the index (LeRobot would read each "
                        "task as its number)");
    for (std::size_t i = 0; i < ti.size(); ++i)
      if (ti[i] != static_cast<std::int64_t>(i))
        throw ConfigError(tasks_path.string() + ": row " + std::to_string(i) + " has task_index " +
                          std::to_string(ti[i]) + " (rows must be 0..T-1 in order)");
    d.tasks = tx;
  } catch (const parquet::ParquetError& e) {
    throw ConfigError(e.what());
  }

  // Episodes (rules 4, 5): row i is episode i, rows contiguous from 0.
  const auto files = sorted_parquet(dir / "meta" / "episodes");
  if (files.empty()) throw ConfigError(dir_text + ": no meta/episodes/*/*.parquet");
  std::int64_t next = 0;
  for (const auto& f : files) {
    try {
      const auto t = parquet::read_file(f.string());
      const std::string w = f.string();
      const auto& idx = column(t, "episode_index", w).ints;
      const auto& len = column(t, "length", w).ints;
      const auto& from = column(t, "dataset_from_index", w).ints;
      const auto& to = column(t, "dataset_to_index", w).ints;
      const auto& dc = column(t, "data/chunk_index", w).ints;
      const auto& df = column(t, "data/file_index", w).ints;
      const auto& tk = column(t, "tasks", w);
      for (std::int64_t r = 0; r < t.rows; ++r) {
        const auto i = static_cast<std::size_t>(r);
        LeRobotEpisode e;
        e.index = idx[i];
        e.length = len[i];
        e.from = from[i];
        e.to = to[i];
        e.data_chunk = static_cast<int>(dc[i]);
        e.data_file = static_cast<int>(df[i]);
        if (!tk.offsets.empty())
          for (auto k = tk.offsets[i]; k < tk.offsets[i + 1]; ++k)
            e.tasks.push_back(tk.texts[static_cast<std::size_t>(k)]);
        if (e.index != static_cast<std::int64_t>(d.episode_rows.size()))
          throw ConfigError(w + ": row " + std::to_string(r) + " is episode " +
                            std::to_string(e.index) + ", expected " +
                            std::to_string(d.episode_rows.size()) + " (row i must be episode i)");
        if (e.from != next || e.to - e.from != e.length)
          throw ConfigError(w + ": episode " + std::to_string(e.index) + " spans rows " +
                            std::to_string(e.from) + ".." + std::to_string(e.to) + " with length " +
                            std::to_string(e.length) + "; expected to start at " +
                            std::to_string(next));
        next = e.to;
        auto optional_int = [&](const char* name) -> std::int64_t {
          try {
            return t.values[t.index(name)].ints.at(i);
          } catch (const std::exception&) {
            return -1;
          }
        };
        e.seed = optional_int("avaloha/seed");
        e.stage = optional_int("avaloha/stage");
        try {
          e.sim_task = t.values[t.index("avaloha/task")].texts.at(i);
        } catch (const std::exception&) {
          e.sim_task.clear();
        }
        for (const auto& cam : d.cameras) {
          LeRobotEpisode::Video v;
          v.key = cam;
          v.chunk = static_cast<int>(column(t, "videos/" + cam + "/chunk_index", w).ints[i]);
          v.file = static_cast<int>(column(t, "videos/" + cam + "/file_index", w).ints[i]);
          v.from_timestamp = column(t, "videos/" + cam + "/from_timestamp", w).reals[i];
          v.to_timestamp = column(t, "videos/" + cam + "/to_timestamp", w).reals[i];
          e.videos.push_back(v);
        }
        d.episode_rows.push_back(std::move(e));
      }
    } catch (const parquet::ParquetError& e) {
      throw ConfigError(e.what());
    }
  }
  if (static_cast<std::int64_t>(d.episode_rows.size()) != d.episodes || next != d.frames)
    throw ConfigError(where + ": total_episodes " + std::to_string(d.episodes) +
                      " and total_frames " + std::to_string(d.frames) + ", but meta/episodes has " +
                      std::to_string(d.episode_rows.size()) + " episodes of " +
                      std::to_string(next) + " frames");

  const fs::path stats_path = dir / "meta" / "stats.json";
  if (fs::exists(stats_path)) {
    try {
      d.stats = hal::read_json_file(stats_path.string(), "dataset stats");
    } catch (const std::exception& e) {
      throw ConfigError(e.what());
    }
    for (auto& f : d.features) {
      if (!d.stats.is_object() || !d.stats.contains(f.name)) continue;
      const json& s = d.stats[f.name];
      auto first = [](const json& v) {
        const json* x = &v;
        while (x->is_array() && !x->empty())
          x = &(*x)[0];
        return x->is_number() ? x->get<double>() : 0.0;
      };
      if (s.contains("mean") && s.contains("std")) {
        f.has_stats = true;
        f.mean_first = first(s["mean"]);
        f.std_first = first(s["std"]);
        f.stat_size = s["mean"].is_array() ? s["mean"].size() : 1;
      }
    }
  }
  return d;
}

}  // namespace

}  // namespace avaloha::app
