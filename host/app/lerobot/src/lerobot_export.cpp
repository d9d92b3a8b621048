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
#include "lerobot_format.hpp"
#include "parquet/parquet.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

using namespace lerobot;  // NOLINT: the dataset's pieces

struct SourceEpisode {
  fs::path file;
  std::int64_t ticks = 0;
  std::string task, sim_task;  // the task's text; the simulation's task (peg_insertion)
  json extras;                 // seed, stage, max_stage, success (what the episode says of itself)
};

}  // namespace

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
  int intervention_dim = 0;  // shared-control episodes: who commanded each arm
  std::vector<std::string> joint_names, cameras, all_cameras;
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
        all_cameras = r.cameras();
        cameras = all_cameras;
        if (!rq.cameras.empty()) {
          // A subset (lerobot-train takes every camera a dataset has): named ones only, in order.
          for (const auto& c : rq.cameras)
            if (std::find(all_cameras.begin(), all_cameras.end(), c) == all_cameras.end()) {
              std::string have;
              for (const auto& a : all_cameras)
                have += (have.empty() ? "" : ", ") + a;
              throw ConfigError("--cameras: " + f.string() + " has no camera " + c + " (it has " +
                                (have.empty() ? std::string("none") : have) + ")");
            }
          cameras = rq.cameras;
        }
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
        if (r.cameras() != all_cameras)
          throw ConfigError(f.string() + " has other cameras than " + files[0].string() +
                            ": one dataset has one set of cameras");
      }
      if (e.ticks < 1) throw ConfigError(f.string() + ": an episode without ticks");
      if (r.has_dataset("observations/intervention")) {
        std::int64_t rows = 0;
        int cols = 0;
        r.matrix("observations/intervention", rows, cols);
        if (intervention_dim > 0 && cols != intervention_dim)
          throw ConfigError(f.string() + ": its intervention flags are for " +
                            std::to_string(cols) + " arms, another episode's for " +
                            std::to_string(intervention_dim) + ": one dataset holds one robot");
        intervention_dim = cols;
      }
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
  // Shared-control episodes (docs/TELEOP.md): who commanded each arm, and what the policy
  // proposed. Where one episode has them, every episode does: one without (a demonstration) was
  // commanded by its operator or demonstrator throughout (1), and no policy proposed anything
  // but what was done (its action).
  if (intervention_dim > 0) {
    vectors.push_back({"avaloha.intervention", "observations/intervention", intervention_dim, {}});
    vectors.push_back({"avaloha.policy_action", "policy_action", joints, joint_names});
  }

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
  auto data = std::make_unique<DataFile>(vectors);
  FileIndex data_at;
  auto flush_data = [&] {
    if (data->rows == 0) return;
    data->write(partial / "data" / (chunk_file(data_at.chunk, data_at.file) + ".parquet"), false);
    ++rep.data_files;
    data = std::make_unique<DataFile>(vectors);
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

  // Episode rows (meta/episodes), and each feature's statistics of every episode.
  EpisodeTable rows;
  std::map<std::string, std::vector<FeatureStats>> per_episode;
  std::vector<std::string> stat_order;
  auto add_stats = [&](const std::string& feature, const FeatureStats& s, bool image) {
    if (!per_episode.count(feature)) stat_order.push_back(feature);
    per_episode[feature].push_back(s);
    rows.add_stats(feature, s, image);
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
      int floats = 1;
      for (const auto& v : vectors)
        floats += v.dim;
      const std::int64_t row_bytes = 4 * floats + 8 * 4;
      if (data->rows > 0 && data->bytes + row_bytes * n >= data_cap) flush_data();
      const FileIndex episode_data_at = data_at;
      std::vector<std::vector<double>> values;
      for (const auto& v : vectors) {
        std::int64_t got = 0;
        int cols = 0;
        std::vector<double> m;
        if (v.name == "avaloha.intervention" && !r.has_dataset(v.source)) {
          m.assign(static_cast<std::size_t>(n * v.dim), 1.0);
          got = n;
          cols = v.dim;
        } else {
          m = r.matrix(
              v.name == "avaloha.policy_action" && !r.has_dataset(v.source) ? "action" : v.source,
              got, cols);
        }
        if (got != n || cols != v.dim)
          throw ConfigError(src.file.string() + ": " + v.source + " is " + std::to_string(got) +
                            "x" + std::to_string(cols) + ", expected " + std::to_string(n) + "x" +
                            std::to_string(v.dim));
        for (double& x : m)
          x = static_cast<float>(x);
        values.push_back(std::move(m));
      }
      std::vector<std::pair<std::string, FeatureStats>> stats;
      data->add_episode(values, vectors, n, e, index, task_index, fps, stats);
      for (std::size_t k = 0; k < vectors.size(); ++k)
        add_stats(stats[k].first, stats[k].second, false);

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
            is.add(rgb.data(), w, h);
            while (next_sample < samples.size() && samples[next_sample] == t)
              ++next_sample;
          }
        }
        v.frames += n;
        ++v.episodes;
        const std::string key = "videos/observation.images." + cam + "/";
        rows.add_int(key + "chunk_index", v.at.chunk);
        rows.add_int(key + "file_index", v.at.file);
        rows.add_real(key + "from_timestamp", from);
        rows.add_real(key + "to_timestamp", from + static_cast<double>(n) / fps);
        add_stats("observation.images." + cam, is.stats(), true);
      }
      for (std::size_t k = vectors.size(); k < stats.size(); ++k)  // the five defaults
        add_stats(stats[k].first, stats[k].second, false);

      rows.add_int("episode_index", e);
      rows.add_task(src.task);
      rows.add_int("length", n);
      rows.add_int("data/chunk_index", episode_data_at.chunk);
      rows.add_int("data/file_index", episode_data_at.file);
      rows.add_int("dataset_from_index", index);
      rows.add_int("dataset_to_index", index + n);
      rows.add_int("meta/episodes/chunk_index", 0);
      rows.add_int("meta/episodes/file_index", 0);
      for (const auto& [k, v] : src.extras.items())
        rows.add_int("avaloha/" + k, v.get<std::int64_t>());
      rows.add_text("avaloha/source", src.file.filename().string());
      rows.add_text("avaloha/task", src.sim_task);
      rows.end_row();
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
    fs::create_directories(partial / "meta" / "episodes" / "chunk-000");
    parquet::write_file((partial / "meta" / "episodes" / "chunk-000" / "file-000.parquet").string(),
                        rows.table(cameras), lerobot_write_options());
    write_tasks(partial / "meta" / "tasks.parquet", tasks, false);
    // meta/stats.json: every feature's episodes folded (rule 8).
    json stats = json::object();
    for (const auto& f : stat_order)
      stats[f] =
          stats_json(aggregate_stats(per_episode[f]), f.rfind("observation.images.", 0) == 0);
    write_json_file(partial / "meta" / "stats.json", stats.dump(4), false);
    // meta/info.json (rule 1).
    InfoSpec spec;
    spec.robot_type = rq.robot_type;
    spec.vectors = vectors;
    spec.cameras = cameras;
    spec.sizes = sizes;
    spec.video = rq.video;
    spec.fps = fps;
    spec.chunk_size = rq.chunk_size;
    spec.data_file_mb = rq.data_file_mb;
    spec.video_file_mb = rq.video_file_mb;
    spec.episodes = static_cast<std::int64_t>(episodes.size());
    spec.frames = index;
    spec.tasks = static_cast<std::int64_t>(tasks.size());
    write_json_file(partial / "meta" / "info.json", info_json(spec).dump(4), false);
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
