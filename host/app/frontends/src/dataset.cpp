#include "app/dataset.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>

#include "app/folder_lock.hpp"
#include "app/rerender.hpp"
#include "app/run_config.hpp"
#include "hal/json_file.hpp"
#include "host/timing.hpp"
#include "parquet/parquet.hpp"
#include "sim/scripted.hpp"
#include "sim/world.hpp"

namespace avaloha::app {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// Written to a temporary name and renamed: an interrupted collection never leaves a torn index.
void save_index(const fs::path& dir, const json& index) {
  const auto tmp = dir / "index.json.tmp";
  {
    std::ofstream f(tmp);
    f << index.dump(1) << "\n";
    if (!f) throw ConfigError("cannot write " + tmp.string() + " (disk full or read-only?)");
  }
  fs::rename(tmp, dir / "index.json");
}

// What drives the folder's episodes: "scripted" (demonstrations) or "dagger:<driver>".
std::string collected_by(const CollectRequest& q) {
  return q.dagger ? "dagger:" + (q.driver.empty() ? std::string("hold") : q.driver) : "scripted";
}

json read_index(const fs::path& dir, const CollectRequest& q) {
  json index = {{"task", q.task},
                {"cameras", q.cameras},
                {"collected_by", collected_by(q)},
                {"attempts", json::array()}};
  if (!fs::exists(dir / "index.json")) return index;
  const auto where = (dir / "index.json").string();
  const auto fix = " (as avaloha collect writes it; move it away to start afresh)";
  try {
    index = hal::read_json_file(where, "dataset index");
    if (!index.is_object() || !index.contains("attempts") || !index["attempts"].is_array())
      throw ConfigError(where + ": must be an object with \"attempts\": [...]" + fix);
    const auto task = hal::string_field(index, "task", "", where);
    const auto cameras = hal::string_field(index, "cameras", "", where);
    if (task != q.task || cameras != q.cameras)
      throw ConfigError(dir.string() + " holds a " + task + " dataset with cameras " + cameras +
                        "; use another --out");
    // Folders from before DAgger hold demonstrations.
    const auto by = hal::string_field(index, "collected_by", "scripted", where);
    if (by != collected_by(q))
      throw ConfigError(dir.string() + " holds episodes collected by " + by + ", not " +
                        collected_by(q) + "; use another --out");
    // What resuming reads of each attempt, checked once here.
    std::size_t i = 0;
    for (const auto& a : index["attempts"]) {
      const auto at = where + " attempts[" + std::to_string(i++) + "]";
      hal::int_field(a, "seed", 0, 0, std::numeric_limits<std::int64_t>::max(), at);
      if (!a.contains("seed")) throw ConfigError(at + ": no \"seed\"" + fix);
      hal::string_field(a, "file", "", at);
      if (!a.contains("file")) throw ConfigError(at + ": no \"file\"" + fix);
      hal::bool_field(a, "success", false, at);
      if (!a.contains("success")) throw ConfigError(at + ": no \"success\"" + fix);
    }
  } catch (const hal::JsonFileError& e) {
    throw ConfigError(e.what());
  }
  return index;
}

constexpr const char* kLeRobotFile = "lerobot:";

bool is_lerobot_file(const std::string& f) {
  return f.rfind(kLeRobotFile, 0) == 0;
}

// The committed episodes of a LeRobot dataset (its info.json's total_episodes; 0 when none yet).
std::int64_t lerobot_episodes(const fs::path& dir) {
  const fs::path info = dir / "meta" / "info.json";
  if (!fs::exists(info)) return 0;
  try {
    return hal::read_json_file(info.string(), "LeRobot info")
        .value("total_episodes", std::int64_t{0});
  } catch (const std::exception& e) {
    throw ConfigError(std::string(e.what()));
  }
}

// Whether episode `n` of a LeRobot dataset succeeded (its avaloha/success in meta/episodes).
bool lerobot_episode_success(const fs::path& dir, std::int64_t n) {
  if (!fs::is_directory(dir / "meta" / "episodes")) return false;
  for (const auto& e : fs::recursive_directory_iterator(dir / "meta" / "episodes")) {
    if (e.path().extension() != ".parquet") continue;
    const parquet::Table t = parquet::read_file(e.path().string());
    const auto& idx = t.values[t.index("episode_index")].ints;
    const auto& ok = t.values[t.index("avaloha/success")].ints;
    for (std::size_t i = 0; i < idx.size() && i < ok.size(); ++i)
      if (idx[i] == n) return ok[i] == 1;
  }
  return false;
}

json attempt_json(const EpisodeResult& r, const std::string& file) {
  const auto& ik = r.timing[host::Stage::kIk];
  json ends = json::object();
  for (const auto& [name, p] : r.objects_end)
    ends[name] = p;
  json a = {{"seed", r.seed},
            {"file", file.empty() ? json(nullptr) : json(file)},
            {"success", r.success},
            {"final_stage", r.final_stage},
            {"best_stage", r.best_stage},
            {"max_stage", r.max_stage},
            {"ticks", r.ticks},
            {"ik_failures", r.ik_failures},
            {"costs_s",
             {{"wall", r.wall_s},
              {"physics", r.physics_s},
              {"render", r.render_s},
              {"ik", ik.mean() * static_cast<double>(ik.count()) / 1e9},
              {"hdf5_write_thread", r.write_s}}},
            {"objects_end", ends}};
  if (!r.dagger.is_null()) a["dagger"] = r.dagger;  // who drove how long, the rule's counts
  return a;
}

// The ticks of one kept attempt that an expert commanded (see demonstrated_ticks).
std::int64_t expert_ticks_of(const json& a) {
  if (a["file"].is_null() || !a["success"].get<bool>()) return 0;
  if (a.contains("dagger")) return a["dagger"].value("expert_ticks", std::int64_t{0});
  return a.value("ticks", std::int64_t{0});
}

}  // namespace

std::int64_t demonstrated_ticks(const std::string& folder) {
  const fs::path index = fs::path(folder) / "index.json";
  if (!fs::exists(index))
    throw ConfigError(folder + " has no index.json: give a folder avaloha collect wrote");
  json j;
  try {
    j = hal::read_json_file(index.string(), "dataset index");
  } catch (const hal::JsonFileError& e) {
    throw ConfigError(e.what());
  }
  if (!j.is_object() || !j.contains("attempts") || !j["attempts"].is_array())
    throw ConfigError(index.string() + ": must be an object with \"attempts\": [...]");
  std::int64_t ticks = 0;
  try {
    for (const auto& a : j["attempts"])
      ticks += expert_ticks_of(a);
  } catch (const json::exception& e) {
    throw ConfigError(index.string() + ": an attempt is not as avaloha collect writes it (" +
                      e.what() + ")");
  }
  return ticks;
}

std::pair<int, int> parse_camera_size(const std::string& text) {
  if (text == "none") return {0, 0};
  const auto x = text.find('x');
  const std::string bad = "--cameras '" + text + "': give HEIGHTxWIDTH (480x640) or none";
  if (x == std::string::npos) throw ConfigError(bad);
  int height = 0, width = 0;
  try {
    std::size_t used_h = 0, used_w = 0;
    height = std::stoi(text.substr(0, x), &used_h);
    width = std::stoi(text.substr(x + 1), &used_w);
    if (used_h != x || used_w != text.size() - x - 1) throw ConfigError(bad);
  } catch (const std::logic_error&) {
    throw ConfigError(bad);
  }
  if (width < 16 || height < 16 || width > 1280 || height > 960) throw ConfigError(bad);
  return {height, width};
}

json CollectReport::to_json(const std::string& task, const std::string& out) const {
  return {{"task", task},
          {"out", out},
          {"episodes", kept},
          {"wanted", wanted},
          {"attempts", attempts},
          {"ticks", kept_ticks},
          {"target_ticks", target_ticks < 0 ? json(nullptr) : json(target_ticks)},
          {"success_rate", attempts ? static_cast<double>(successes) / attempts : 0.0},
          {"interrupted", interrupted},
          {"index", index_path}};
}

CollectReport collect_dataset(const CollectRequest& q,
                              const std::function<void(const CollectAttempt&)>& on_attempt,
                              const std::function<void(int kept)>& on_resume) {
  if (!sim::has_demonstrator(q.task))
    throw ConfigError("--task " + q.task + ": no scripted demonstrator for it yet");
  const auto [height, width] = parse_camera_size(q.cameras);
  if (q.two_arm && width == 0)
    throw ConfigError("--two-arm re-renders the cameras: it needs --cameras, not none");
  if (q.out.empty()) throw ConfigError("--out: give the dataset folder");
  if (!q.match.empty() && q.dagger)
    throw ConfigError(
        "--match-ticks collects demonstrations to match DAgger episodes: not with "
        "--dagger");
  std::int64_t target = -1;
  std::set<fs::path> matched;
  for (const auto& m : q.match) {
    const auto where = fs::weakly_canonical(m);
    if (where == fs::weakly_canonical(q.out))
      throw ConfigError("--match-ticks " + m + " is --out itself: match another folder");
    if (!matched.insert(where).second)
      throw ConfigError("--match-ticks " + m + " is given twice: each folder counts once");
    target = std::max<std::int64_t>(target, 0) + demonstrated_ticks(m);
  }
  const fs::path dir(q.out);
  fs::create_directories(dir);
  const FolderLock lock(dir, ".collect.lock", "collected by another avaloha collect");
  json index = read_index(dir, q);
  // Resume: seeds already tried are not tried again; kept episodes are counted.
  std::set<std::uint64_t> tried;
  CollectReport report;
  report.wanted = q.episodes;
  report.target_ticks = target;
  report.index_path = (dir / "index.json").string();
  if (target >= 0) index["matched"] = {{"folders", q.match}, {"ticks", target}};
  const bool lerobot = q.format == RecordFormat::kLeRobot;
  if (lerobot && q.two_arm)
    throw ConfigError(
        "--two-arm re-renders HDF5 episodes: collect HDF5 with --two-arm, then "
        "avaloha dataset export each folder");
  // An attempt cut off while its episode was being appended: the dataset says whether it got in.
  if (lerobot) {
    const std::int64_t committed = lerobot_episodes(dir);
    json kept_attempts = json::array();
    for (auto a : index["attempts"]) {
      if (a.value("pending", false)) {
        const std::string f = a["file"].get<std::string>();
        const std::int64_t n = std::stoll(f.substr(std::string(kLeRobotFile).size()));
        if (n >= committed) continue;  // not in: the seed is tried again
        a.erase("pending");
        a["success"] = lerobot_episode_success(dir, n);
      }
      kept_attempts.push_back(a);
    }
    index["attempts"] = kept_attempts;
    save_index(dir, index);
  }
  for (const auto& a : index["attempts"]) {
    tried.insert(a["seed"].get<std::uint64_t>());
    if (!a["file"].is_null() && is_lerobot_file(a["file"].get<std::string>())) {
      const std::string f = a["file"].get<std::string>();
      const std::int64_t n = std::stoll(f.substr(std::string(kLeRobotFile).size()));
      if (n >= lerobot_episodes(dir))
        throw ConfigError("index.json lists " + f + " but the LeRobot dataset in " + dir.string() +
                          " has " + std::to_string(lerobot_episodes(dir)) +
                          " episodes: restore it or remove the entry");
      if (a["success"].get<bool>()) ++report.kept;
    } else if (!a["file"].is_null()) {
      if (!fs::exists(dir / a["file"].get<std::string>()))
        throw ConfigError("index.json lists " + a["file"].get<std::string>() +
                          " but it is not in " + dir.string() + ": restore it or remove its entry");
      if (a["success"].get<bool>()) ++report.kept;
    }
    report.kept_ticks += expert_ticks_of(a);
  }
  report.resumed = report.kept > 0;
  if (report.resumed && on_resume) on_resume(report.kept);
  // Left by an interruption (the lock says no other collection is writing here): never an
  // episode, since only complete files get their name.
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".partial") fs::remove(e.path());
  const fs::path two_dir = fs::path(dir.string() + "_2arms");
  // An episode written whole but cut off before index.json took it (killed during its 2-arm
  // re-render, say) belongs to no attempt: its seed is tried again, so the file goes.
  std::set<std::string> listed;
  for (const auto& a : index["attempts"])
    if (!a["file"].is_null()) listed.insert(a["file"].get<std::string>());
  for (const auto& d : {dir, two_dir}) {
    if (!fs::is_directory(d)) continue;
    for (const auto& e : fs::directory_iterator(d)) {
      const auto name = e.path().filename().string();
      if (name.rfind("episode_", 0) == 0 && e.path().extension() == ".hdf5" && !listed.count(name))
        fs::remove(e.path());
    }
  }
  const int max_attempts = q.max_attempts > 0 ? q.max_attempts : 2 * q.episodes;
  std::uint64_t seed = q.first_seed;
  auto stopped = [&] { return q.stop && q.stop->load(); };
  // With --match-ticks, `episodes` caps what the ticks ask.
  while (!report.done() && report.kept < q.episodes &&
         static_cast<int>(index["attempts"].size()) < max_attempts && !stopped()) {
    while (tried.count(seed))
      ++seed;
    std::int64_t in_dataset = 0;
    for (const auto& a : index["attempts"])
      in_dataset += !a["file"].is_null();
    const std::string file = lerobot
                                 ? kLeRobotFile + std::to_string(in_dataset)
                                 : "episode_" + std::to_string(index["attempts"].size()) + ".hdf5";
    if (lerobot) {
      // Said before the run: a kill after the episode is in the dataset and before the index
      // is saved is then found on resume instead of repeating the seed.
      json pending = {{"seed", seed}, {"file", file}, {"success", false}, {"pending", true}};
      json with = index;
      with["attempts"].push_back(pending);
      save_index(dir, with);
    }
    EpisodeRequest req;
    req.task = q.task;
    req.seed = seed;
    req.width = width;
    req.height = height;
    req.compression = q.compression;
    req.episode_path = lerobot ? dir.string() : (dir / file).string();
    req.format = q.format;
    req.codec = q.codec;
    req.task_text = q.task_text;
    // A LeRobot dataset gets only the episodes it keeps: a dropped failure is never written.
    req.keep_failed = !lerobot || q.keep_failed;
    req.stop = q.stop;
    req.dagger = q.dagger;
    req.driver = q.driver;
    req.max_ticks = q.max_ticks;
    CollectAttempt attempt{run_scripted_episode(req), "", 0};
    const EpisodeResult& r = attempt.result;
    if (!r.completed) {  // interrupted: nothing of this attempt is kept, the seed not spent
      if (lerobot) save_index(dir, index);
      break;
    }
    tried.insert(seed);
    const bool keep_file = r.saved && (r.success || q.keep_failed);
    if (r.saved && !keep_file && !lerobot) fs::remove(dir / file);
    if (keep_file) attempt.file = file;
    if (r.success) {
      ++report.kept;
      if (q.two_arm && keep_file) {
        fs::create_directories(two_dir);
        rerender_two_arm((dir / file).string(), (two_dir / file).string(), width, height,
                         r.joint_names);
      }
    }
    index["attempts"].push_back(attempt_json(r, attempt.file));
    report.kept_ticks += expert_ticks_of(index["attempts"].back());
    save_index(dir, index);
    attempt.kept = report.kept;
    attempt.kept_ticks = report.kept_ticks;
    if (on_attempt) on_attempt(attempt);
    ++seed;
  }
  for (const auto& a : index["attempts"]) {
    ++report.attempts;
    report.successes += a["success"].get<bool>();
  }
  report.interrupted = stopped();
  return report;
}

}  // namespace avaloha::app
