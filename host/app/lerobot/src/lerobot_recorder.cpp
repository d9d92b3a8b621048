// The live LeRobot recorder (lerobot_recorder.hpp): rings of preallocated slots between the tick
// and one encoder thread per camera and a collector for the joints; the episode committed at the
// end through an intent log (.avaloha_pending/) with info.json, written last, as the commit point.
#include "app/lerobot_recorder.hpp"

#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>

#include "app/config_error.hpp"
#include "app/episode_formats.hpp"
#include "app/folder_lock.hpp"
#include "app/lerobot_dataset.hpp"
#include "app/lerobot_recovery.hpp"
#include "hal/json_file.hpp"
#include "lerobot_format.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace lerobot;  // NOLINT: the dataset's pieces

namespace {

// This thread's CPU time: what an encoder costs, whoever else shares the cores.
std::int64_t thread_cpu_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// A test's way to stop the process at each step of the commit (AVALOHA_LEROBOT_CRASH_AT=step):
// what a power cut there leaves is what recover_lerobot_dataset must put right.
const char* crash_at() {
  static const char* at = std::getenv("AVALOHA_LEROBOT_CRASH_AT");
  return at;
}
void crash_point(const char* step) {
  if (crash_at() != nullptr && std::strcmp(crash_at(), step) == 0) std::_Exit(137);
}
// "tick:N": the process ends as the Nth tick of an episode is handed over (mid-recording).
std::int64_t crash_tick() {
  static const std::int64_t n = crash_at() != nullptr && std::strncmp(crash_at(), "tick:", 5) == 0
                                    ? std::atoll(crash_at() + 5)
                                    : -1;
  return n;
}

// The writer threads yield to the loop: on a machine with fewer cores than cameras, an encoder
// that is behind catches up between ticks rather than delaying one (a thread's own nice value;
// lowering it needs no privilege). x264's threads, made by this one, inherit it.
void lower_priority() noexcept {
  (void)::setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), 10);
}

// The next file index after every one listed (chunk-XXX/file-YYY.ext) under `dir`.
FileIndex next_file_after(const fs::path& dir, const std::string& ext, int chunk_size) {
  std::optional<FileIndex> last;
  if (fs::is_directory(dir))
    for (const auto& c : fs::directory_iterator(dir)) {
      int chunk = 0;
      if (std::sscanf(c.path().filename().c_str(), "chunk-%d", &chunk) != 1 || !c.is_directory())
        continue;
      for (const auto& f : fs::directory_iterator(c.path())) {
        int file = 0;
        if (f.path().extension() != ext ||
            std::sscanf(f.path().filename().c_str(), "file-%d", &file) != 1)
          continue;
        const FileIndex at{chunk, file};
        if (!last || *last < at) last = at;
      }
    }
  if (!last) return {};
  last->advance(chunk_size);
  return *last;
}

}  // namespace

// One camera: its ring of frames, its encoder thread, its statistics.
struct LeRobotRecorder::Camera {
  std::string name;
  int width = 0, height = 0;
  std::size_t bytes = 0;
  std::vector<std::vector<std::uint8_t>> slots;
  host::SpscCursor cursor;
  std::unique_ptr<Mp4Writer> writer;
  FileIndex at;
  fs::path file;  // relative to the dataset
  ImageStats stats;
  std::thread thread;
  std::string failure;  // set by the thread before failed_
  explicit Camera(std::size_t n) : cursor(n) {}
};

// What the dataset holds already, and where this episode's files go.
struct LeRobotRecorder::State {
  fs::path dir;
  std::unique_ptr<FolderLock> lock;
  int fps = 0;
  std::vector<VectorFeature> vectors;
  std::map<std::string, std::pair<int, int>> sizes;
  std::vector<std::string> camera_names;
  std::int64_t frames = 0;  // committed
  std::vector<std::string> tasks;
  json stats = json::object();
  bool had_tasks = false, had_stats = false;
  FileIndex data_at, meta_at;
  std::string task;
  std::map<std::string, std::int64_t> ints;  // attributes kept as avaloha/* columns
  std::vector<std::pair<std::string, parquet::Table>> tables;
};

LeRobotRecorder::LeRobotRecorder(host::EpisodeInfo info, LeRobotRecordOptions options)
    : info_(std::move(info)),
      options_(std::move(options)),
      state_(std::make_unique<State>()),
      row_cursor_(static_cast<std::uint64_t>(std::max(1, info_.queue_ticks))) {
  State& s = *state_;
  s.dir = fs::path(info_.path);
  const std::string where = "LeRobot dataset " + info_.path;
  if (info_.path.empty()) throw ConfigError("record.episode: name the LeRobot dataset's folder");
  s.fps = static_cast<int>(std::lround(info_.fps));
  if (s.fps < 1 || std::abs(info_.fps - s.fps) > 1e-6)
    throw ConfigError(where + ": the loop runs at " + std::to_string(info_.fps) +
                      " Hz; a LeRobot dataset needs a whole number of frames a second (set "
                      "period_ms to 20 or 40)");
  const std::size_t joints = info_.joint_names.size();
  s.vectors = {{"observation.state", "", static_cast<int>(joints), info_.joint_names},
               {"observation.velocity", "", static_cast<int>(joints), info_.joint_names},
               {"action", "", static_cast<int>(joints), info_.joint_names}};
  for (const auto& [name, width] : info_.extras)
    s.vectors.push_back({name == "all_qpos" ? "avaloha.sim_state"
                                            : "avaloha." + (name[0] == '/' ? name.substr(1) : name),
                         "",
                         width,
                         {}});
  for (const auto& c : info_.cameras) {
    if (c.width % 2 || c.height % 2)
      throw ConfigError(where + ": camera " + c.name + " is " + std::to_string(c.width) + "x" +
                        std::to_string(c.height) + "; videos need an even width and height");
    s.sizes[c.name] = {c.width, c.height};
    s.camera_names.push_back(c.name);
  }
  s.task = options_.task_text.empty() ? info_.task : options_.task_text;
  if (s.task.empty()) throw ConfigError(where + ": the episode has no task text");

  try {
    fs::create_directories(s.dir);
  } catch (const fs::filesystem_error& e) {
    throw ConfigError(where + ": cannot make the folder (" + e.code().message() + ")");
  }
  s.lock = std::make_unique<FolderLock>(s.dir, ".record.lock", "recorded into");
  (void)recover_lerobot_dataset(s.dir.string());

  if (fs::exists(s.dir / "meta" / "info.json")) {
    // Appending: the dataset must be of this robot, rate and cameras.
    const LeRobotDataset ds = read_lerobot_dataset(s.dir.string());
    if (ds.fps != s.fps)
      throw ConfigError(where + " runs at " + std::to_string(ds.fps) + " fps, this run at " +
                        std::to_string(s.fps) + ": one dataset has one rate; give another folder");
    std::vector<std::string> theirs, ours;
    for (const auto& f : ds.features)
      if (f.name.rfind("observation.images.", 0) == 0 || f.dtype != "int64")
        theirs.push_back(f.name + "[" + std::to_string(f.shape.empty() ? 0 : f.shape[0]) + "]");
    InfoSpec spec;
    spec.vectors = s.vectors;
    spec.cameras = s.camera_names;
    spec.sizes = s.sizes;
    spec.fps = s.fps;
    const auto planned = info_json(spec);
    for (const auto& [k, f] : planned["features"].items())
      if (k.rfind("observation.images.", 0) == 0 || f["dtype"] != "int64")
        ours.push_back(k + "[" + std::to_string(f["shape"][0].get<std::int64_t>()) + "]");
    std::sort(theirs.begin(), theirs.end());
    std::sort(ours.begin(), ours.end());
    if (theirs != ours) {
      auto text = [](const std::vector<std::string>& v) {
        std::string t;
        for (const auto& x : v)
          t += (t.empty() ? "" : " ") + x;
        return t;
      };
      throw ConfigError(where + " holds other features (" + text(theirs) + ") than this run (" +
                        text(ours) +
                        "): one dataset holds one robot, one set of cameras and "
                        "one frame size; give another folder");
    }
    episode_ = ds.episodes;
    s.frames = ds.frames;
    s.tasks = ds.tasks;
    if (ds.stats.is_object()) s.stats = ds.stats;
    s.had_tasks = true;
    s.had_stats = ds.stats.is_object();
  }
  // Resuming always starts new files (as LeRobot does): one data file, one episode row file and
  // one MP4 a camera for each episode recorded live.
  s.data_at = next_file_after(s.dir / "data", ".parquet", options_.chunk_size);
  s.meta_at = next_file_after(s.dir / "meta" / "episodes", ".parquet", options_.chunk_size);

  const auto slots = static_cast<std::size_t>(std::max(1, info_.queue_ticks));
  row_width_ = 3 * joints;
  for (const auto& [name, width] : info_.extras) {
    row_width_ += static_cast<std::size_t>(width);
    extra_staging_.emplace_back(static_cast<std::size_t>(width), 0.0);
  }
  rows_.assign(slots, std::vector<double>(row_width_, 0.0));
  for (const auto& c : info_.cameras) {
    auto cam = std::make_unique<Camera>(slots);
    cam->name = c.name;
    cam->width = c.width;
    cam->height = c.height;
    cam->bytes = static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height) * 3;
    cam->slots.assign(slots, std::vector<std::uint8_t>(cam->bytes, 0));
    const std::string key = "observation.images." + c.name;
    cam->at = next_file_after(s.dir / "videos" / key, ".mp4", options_.chunk_size);
    cam->file = fs::path("videos") / key / (chunk_file(cam->at.chunk, cam->at.file) + ".mp4");
    fs::create_directories((s.dir / cam->file).parent_path());
    try {
      cam->writer = std::make_unique<Mp4Writer>((s.dir / cam->file).string(), c.width, c.height,
                                                s.fps, options_.video);
    } catch (const VideoError& e) {
      throw ConfigError(where + ": " + e.what());
    }
    cameras_.push_back(std::move(cam));
  }
  collected_.reserve(row_width_ * 3000);  // a minute at 50 Hz before the collector grows it
  collector_ = std::thread([this] {
    lower_priority();
    std::uint64_t h = 0;
    while (row_cursor_.wait(h)) {
      const auto& row = rows_[h % rows_.size()];
      collected_.insert(collected_.end(), row.begin(), row.end());
      row_cursor_.release(h);
    }
  });
  for (auto& cp : cameras_) {
    Camera* c = cp.get();
    c->thread = std::thread([this, c] {
      lower_priority();
      std::uint64_t h = 0;
      while (c->cursor.wait(h)) {
        const auto& frame = c->slots[h % c->slots.size()];
        if (!failed_.load()) {
          const std::int64_t t0 = thread_cpu_ns();
          try {
            c->writer->add(frame.data());
            c->stats.add(frame.data(), c->width, c->height);
          } catch (const std::exception& e) {
            c->failure = e.what();
            failed_.store(true);
          }
          write_ns_.fetch_add(thread_cpu_ns() - t0, std::memory_order_relaxed);
        }
        c->cursor.release(h);
      }
    });
  }
}

LeRobotRecorder::~LeRobotRecorder() {
  if (!done_) discard();
}

void LeRobotRecorder::stage_extra(std::size_t index, std::span<const double> row) noexcept {
  if (index >= extra_staging_.size()) return;
  auto& dst = extra_staging_[index];
  std::copy_n(row.begin(), std::min(row.size(), dst.size()), dst.begin());
}

void LeRobotRecorder::on_tick(const host::TickRecord& r) noexcept {
  if (done_ || failed_.load(std::memory_order_relaxed)) return;
  auto any_full = [&] {
    if (row_cursor_.full()) return true;
    for (const auto& c : cameras_)
      if (c->cursor.full()) return true;
    return false;
  };
  if (any_full()) {
    bool freed = false;
    if (info_.wait_when_full) {  // lockstep: a dropped tick would break the episode
      const std::int64_t until = now_ns() + info_.wait_bound_ns;
      while (now_ns() < until)
        if (!any_full()) {
          freed = true;
          break;
        } else {
          std::this_thread::sleep_for(std::chrono::microseconds(200));
        }
    }
    if (!freed) {
      // A frame missing from one video would shift every later one against the data: the
      // episode stops recording here instead (the loop stops on it where on_error says so).
      dropped_.fetch_add(1, std::memory_order_relaxed);
      failed_.store(true);
      return;
    }
  }
  const std::int64_t c0 = now_ns();
  const std::size_t joints = info_.joint_names.size();
  auto& row = rows_[row_cursor_.next() % rows_.size()];
  const auto n = std::min<std::size_t>(joints, static_cast<std::size_t>(std::max(0, r.joints)));
  std::fill(row.begin(), row.end(), 0.0);
  std::copy_n(r.position.begin(), n, row.begin());
  std::copy_n(r.velocity.begin(), n, row.begin() + static_cast<std::ptrdiff_t>(joints));
  std::copy_n(r.command.begin(), n, row.begin() + static_cast<std::ptrdiff_t>(2 * joints));
  std::size_t at = 3 * joints;
  for (const auto& e : extra_staging_) {
    std::copy(e.begin(), e.end(), row.begin() + static_cast<std::ptrdiff_t>(at));
    at += e.size();
  }
  for (std::size_t c = 0; c < cameras_.size(); ++c) {
    Camera& cam = *cameras_[c];
    auto& slot = cam.slots[cam.cursor.next() % cam.slots.size()];
    const bool fits = c < r.frames.size() && r.frames[c].rgb != nullptr &&
                      r.frames[c].width == cam.width && r.frames[c].height == cam.height;
    if (fits)
      std::memcpy(slot.data(), r.frames[c].rgb, cam.bytes);
    else
      std::memset(slot.data(), 0, cam.bytes);  // nothing delivered: black, as the HDF5 episode
  }
  copy_ns_.fetch_add(now_ns() - c0, std::memory_order_relaxed);
  row_cursor_.publish();
  for (auto& cam : cameras_)
    cam->cursor.publish();
  if (recorded_.fetch_add(1, std::memory_order_relaxed) + 1 == crash_tick()) std::_Exit(137);
}

void LeRobotRecorder::add_table(const std::string& name, std::vector<std::string> columns,
                                std::vector<double> values) {
  parquet::Table t;
  const std::size_t width = columns.size();
  for (auto& c : columns) {
    t.columns.push_back({std::move(c), parquet::Physical::kDouble, false, false});
    t.values.emplace_back();
  }
  const std::size_t rows = width ? values.size() / width : 0;
  for (std::size_t r = 0; r < rows; ++r)
    for (std::size_t c = 0; c < width; ++c)
      t.values[c].reals.push_back(values[r * width + c]);
  t.rows = static_cast<std::int64_t>(rows);
  state_->tables.emplace_back(name, std::move(t));
}

void LeRobotRecorder::set_attribute(const std::string&, const std::string&) {}
void LeRobotRecorder::set_attribute(const std::string& name, double value) {
  state_->ints[name] = static_cast<std::int64_t>(std::llround(value));
}
void LeRobotRecorder::set_attribute(const std::string& name, std::int64_t value) {
  state_->ints[name] = value;
}

void LeRobotRecorder::stop_threads() noexcept {
  row_cursor_.close();
  for (auto& c : cameras_)
    c->cursor.close();
  if (collector_.joinable()) collector_.join();
  for (auto& c : cameras_)
    if (c->thread.joinable()) c->thread.join();
}

void LeRobotRecorder::discard() noexcept {
  if (done_) return;
  done_ = true;
  stop_threads();
  for (auto& c : cameras_)
    c->writer.reset();  // removes its .partial
}

bool LeRobotRecorder::finish() {
  if (done_) return !kept_.empty();
  done_ = true;
  stop_threads();
  for (const auto& c : cameras_)
    if (!c->failure.empty()) error_ = "camera " + c->name + ": " + c->failure;
  if (error_.empty() && failed_.load())
    error_ = "the encoders fell behind the loop (" + std::to_string(dropped_.load()) +
             " ticks not taken); the episode stopped there and is not kept";
  if (error_.empty() && recorded_.load() == 0) error_ = "no ticks were recorded";
  if (!error_.empty()) {
    for (auto& c : cameras_)
      c->writer.reset();
    return false;
  }
  try {
    commit();
  } catch (const std::exception& e) {
    error_ = std::string("saving the episode into ") + info_.path + ": " + e.what();
    for (auto& c : cameras_)
      c->writer.reset();
    (void)recover_lerobot_dataset(info_.path);
    return false;
  }
  kept_ = info_.path + "#" + std::to_string(episode_);
  return true;
}

// The commit, in an order a crash at any step can be put right from: the intent log (what this
// episode will add, and tasks and stats as they were), the videos, the data file, the episode's
// row, tasks and stats, then info.json, which makes the episode part of the dataset.
void LeRobotRecorder::commit() {
  State& s = *state_;
  const std::int64_t n = recorded_.load();
  const std::size_t joints = info_.joint_names.size();
  const fs::path data_file =
      fs::path("data") / (chunk_file(s.data_at.chunk, s.data_at.file) + ".parquet");
  const fs::path meta_file =
      fs::path("meta") / "episodes" / (chunk_file(s.meta_at.chunk, s.meta_at.file) + ".parquet");
  const fs::path pending = s.dir / kLeRobotPending;
  fs::create_directories(pending);
  json files = json::array({data_file.string(), meta_file.string()});
  for (const auto& c : cameras_)
    files.push_back(c->file.string());
  for (const auto& [name, t] : s.tables)
    files.push_back((fs::path("avaloha") / name /
                     ("episode-" + std::to_string(1000000 + episode_).substr(1) + ".parquet"))
                        .string());
  for (const char* name : {"tasks.parquet", "stats.json"})
    if (fs::exists(s.dir / "meta" / name))
      fs::copy_file(s.dir / "meta" / name, pending / name, fs::copy_options::overwrite_existing);
  write_json_file(pending / "episode.json",
                  json{{"episode", episode_},
                       {"files", files},
                       {"had_tasks.parquet", fs::exists(s.dir / "meta" / "tasks.parquet")},
                       {"had_stats.json", fs::exists(s.dir / "meta" / "stats.json")}}
                      .dump(1),
                  true);
  crash_point("logged");

  for (auto& c : cameras_) {
    c->writer->finish();  // into place under its name
    c->writer.reset();
  }
  crash_point("videos");

  // The columns: state, velocity, action, then the extras, as float32 values.
  std::vector<std::vector<double>> values(s.vectors.size());
  for (std::int64_t t = 0; t < n; ++t) {
    const double* row = &collected_[static_cast<std::size_t>(t) * row_width_];
    std::size_t at = 0;
    for (std::size_t k = 0; k < s.vectors.size(); ++k) {
      const auto w = static_cast<std::size_t>(s.vectors[k].dim);
      for (std::size_t i = 0; i < w; ++i)
        values[k].push_back(static_cast<float>(row[at + i]));
      at += w;
    }
  }
  (void)joints;
  auto task_it = std::find(s.tasks.begin(), s.tasks.end(), s.task);
  const auto task_index = static_cast<std::int64_t>(task_it - s.tasks.begin());
  if (task_it == s.tasks.end()) s.tasks.push_back(s.task);
  DataFile data(s.vectors);
  std::vector<std::pair<std::string, FeatureStats>> stats;
  data.add_episode(values, s.vectors, n, episode_, s.frames, task_index, s.fps, stats);
  data.write(s.dir / data_file, true);
  crash_point("data");

  EpisodeTable row;
  row.add_int("episode_index", episode_);
  row.add_task(s.task);
  row.add_int("length", n);
  row.add_int("data/chunk_index", s.data_at.chunk);
  row.add_int("data/file_index", s.data_at.file);
  row.add_int("dataset_from_index", s.frames);
  row.add_int("dataset_to_index", s.frames + n);
  for (const auto& c : cameras_) {
    const std::string key = "videos/observation.images." + c->name + "/";
    row.add_int(key + "chunk_index", c->at.chunk);
    row.add_int(key + "file_index", c->at.file);
    row.add_real(key + "from_timestamp", 0.0);
    row.add_real(key + "to_timestamp", static_cast<double>(n) / s.fps);
  }
  row.add_int("meta/episodes/chunk_index", s.meta_at.chunk);
  row.add_int("meta/episodes/file_index", s.meta_at.file);
  std::vector<std::pair<std::string, FeatureStats>> ordered;  // vectors, cameras, defaults
  for (std::size_t k = 0; k < s.vectors.size(); ++k)
    ordered.push_back(stats[k]);
  for (const auto& c : cameras_)
    ordered.emplace_back("observation.images." + c->name, c->stats.stats());
  for (std::size_t k = s.vectors.size(); k < stats.size(); ++k)
    ordered.push_back(stats[k]);
  for (const auto& [f, st] : ordered)
    row.add_stats(f, st, f.rfind("observation.images.", 0) == 0);
  const std::int64_t max_stage = s.ints.count("max_stage") ? s.ints["max_stage"] : -1;
  const std::int64_t stage = s.ints.count("stage") ? s.ints["stage"] : -1;
  row.add_int("avaloha/seed", static_cast<std::int64_t>(info_.seed));
  row.add_int("avaloha/stage", stage);
  row.add_int("avaloha/max_stage", max_stage);
  row.add_int("avaloha/success", s.ints.count("success") ? s.ints["success"] : -1);
  row.add_text("avaloha/source", "live:" + info_.backend);
  row.add_text("avaloha/task", info_.task);
  row.end_row();
  fs::create_directories((s.dir / meta_file).parent_path());
  write_parquet_atomic(s.dir / meta_file, row.table(s.camera_names), lerobot_write_options());
  for (const auto& [name, t] : s.tables) {
    const fs::path p = s.dir / "avaloha" / name /
                       ("episode-" + std::to_string(1000000 + episode_).substr(1) + ".parquet");
    fs::create_directories(p.parent_path());
    write_parquet_atomic(p, t, lerobot_write_options());
  }
  crash_point("episode_row");

  write_tasks(s.dir / "meta" / "tasks.parquet", s.tasks, true);
  crash_point("tasks");
  // stats.json: the dataset's so far folded with this episode's (the same fold as over every
  // episode: min, max, count-weighted mean, pooled variance, the quantiles' envelope).
  json next = json::object();
  for (const auto& [f, st] : ordered) {
    const bool image = f.rfind("observation.images.", 0) == 0;
    FeatureStats folded = st;
    if (s.stats.contains(f))
      folded = aggregate_stats({stats_from_json(s.stats[f], "meta/stats.json " + f), st});
    next[f] = stats_json(folded, image);
  }
  write_json_file(s.dir / "meta" / "stats.json", next.dump(4), true);
  crash_point("stats");

  InfoSpec spec;
  spec.vectors = s.vectors;
  spec.cameras = s.camera_names;
  spec.sizes = s.sizes;
  spec.video = options_.video;
  spec.fps = s.fps;
  spec.chunk_size = options_.chunk_size;
  spec.episodes = episode_ + 1;
  spec.frames = s.frames + n;
  spec.tasks = static_cast<std::int64_t>(s.tasks.size());
  write_json_file(s.dir / "meta" / "info.json", info_json(spec).dump(4), true);
  crash_point("info");
  std::error_code ec;
  fs::remove_all(pending, ec);
  s.frames += n;
  s.stats = std::move(next);
}

void register_lerobot_recording() {
  register_episode_format(
      RecordFormat::kLeRobot, [](const host::EpisodeInfo& info, const RecordConfig& record) {
        LeRobotRecordOptions o;
        o.task_text = record.task_text;
        o.video.codec = record.codec == "av1" ? VideoCodec::kAv1 : VideoCodec::kH264;
        return std::make_unique<LeRobotRecorder>(info, o);
      });
}

}  // namespace avaloha::app
