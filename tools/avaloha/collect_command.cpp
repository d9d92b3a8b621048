// `avaloha collect`: scripted demonstrations recorded as a dataset folder: one HDF5 episode per
// kept demonstration, index.json with every attempt's seed, outcome and stage, progress with an
// estimate of the time left, and resume after an interruption without losing or repeating one.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <set>

#include "app/scripted.hpp"
#include "common.hpp"
#include "host/timing.hpp"
#include "rerender.hpp"
#include "sim/world.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct CollectOptions {
  std::string task = "peg_insertion";
  int episodes = 10;
  std::uint64_t first_seed = 0;
  int max_attempts = 0;  // 0: 2 x episodes
  std::string out = "data/peg_insertion";
  std::string cameras = "480x640";
  std::string failed = "drop";  // drop | mark
  bool two_arm = false;  // also <out>_2arms: the kept episodes re-rendered in the 2-arm scene
  int compression = 1;
  bool json = false;
};

// Written to a temporary name and renamed: an interrupted collection never leaves a torn index.
void save_index(const fs::path& dir, const json& index) {
  const auto tmp = dir / "index.json.tmp";
  {
    std::ofstream f(tmp);
    f << index.dump(1) << "\n";
    if (!f) throw UsageError("cannot write " + tmp.string());
  }
  fs::rename(tmp, dir / "index.json");
}

int collect(const CollectOptions& o) {
  if (!sim::has_demonstrator(o.task))
    throw UsageError("--task " + o.task + ": no scripted demonstrator for it yet");
  int width = 0, height = 0;
  if (o.cameras != "none") {
    const auto x = o.cameras.find('x');
    try {
      height = std::stoi(o.cameras.substr(0, x));
      width = std::stoi(o.cameras.substr(x + 1));
    } catch (const std::exception&) {
      throw UsageError("--cameras '" + o.cameras + "': give HEIGHTxWIDTH (480x640) or none");
    }
    if (x == std::string::npos || width < 16 || height < 16 || width > 1280 || height > 960)
      throw UsageError("--cameras '" + o.cameras + "': give HEIGHTxWIDTH (480x640) or none");
  }
  const fs::path dir(o.out);
  fs::create_directories(dir);
  json index = {{"task", o.task}, {"cameras", o.cameras}, {"attempts", json::array()}};
  if (fs::exists(dir / "index.json")) {
    try {
      std::ifstream f(dir / "index.json");
      index = json::parse(f);
    } catch (const json::exception& e) {
      throw UsageError((dir / "index.json").string() +
                       " is not a valid index (move it away to start afresh): " + e.what());
    }
    if (index.value("task", "") != o.task || index.value("cameras", "") != o.cameras)
      throw UsageError(dir.string() + " holds a " + index.value("task", "?") +
                       " dataset with "
                       "cameras " +
                       index.value("cameras", "?") + "; use another --out");
  }
  // Resume: seeds already tried are not tried again; kept episodes are counted.
  std::set<std::uint64_t> tried;
  int kept = 0;
  for (const auto& a : index["attempts"]) {
    tried.insert(a["seed"].get<std::uint64_t>());
    if (!a["file"].is_null()) {
      if (!fs::exists(dir / a["file"].get<std::string>()))
        throw UsageError("index.json lists " + a["file"].get<std::string>() + " but it is not in " +
                         dir.string() + ": restore it or remove its entry");
      if (a["success"].get<bool>()) ++kept;
    }
  }
  // Left by an interruption: never an episode (only complete files get their name).
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".partial") fs::remove(e.path());

  const fs::path two_dir = fs::path(dir.string() + "_2arms");
  if (o.two_arm && width == 0)
    throw UsageError("--two-arm re-renders the cameras: it needs --cameras, not none");
  const int max_attempts = o.max_attempts > 0 ? o.max_attempts : 2 * o.episodes;
  const StopOnSignal stop;
  const auto t0 = std::chrono::steady_clock::now();
  int attempts_now = 0, successes_now = 0;
  if (kept > 0)
    std::cerr << "avaloha collect: resuming " << dir.string() << ": " << kept << " of "
              << o.episodes << " episodes already there\n";
  std::uint64_t seed = o.first_seed;
  while (kept < o.episodes && static_cast<int>(index["attempts"].size()) < max_attempts &&
         !stop.requested()) {
    while (tried.count(seed))
      ++seed;
    const std::string file = "episode_" + std::to_string(index["attempts"].size()) + ".hdf5";
    app::EpisodeRequest req;
    req.task = o.task;
    req.seed = seed;
    req.width = width;
    req.height = height;
    req.compression = o.compression;
    req.episode_path = (dir / file).string();
    req.stop = &stop.flag();
    const app::EpisodeResult r = app::run_scripted_episode(req);
    if (!r.completed) {  // interrupted: nothing of this attempt is kept, the seed is not spent
      std::cerr << "avaloha collect: seed " << seed << " stopped (" << r.stop << ")\n";
      break;
    }
    tried.insert(seed);
    ++attempts_now;
    const bool keep_file = r.saved && (r.success || o.failed == "mark");
    if (r.saved && !keep_file) fs::remove(dir / file);
    if (r.success) {
      ++kept;
      ++successes_now;
      if (o.two_arm && keep_file) {
        fs::create_directories(two_dir);
        rerender_two_arm((dir / file).string(), (two_dir / file).string(), width, height,
                         r.joint_names);
      }
    }
    index["attempts"].push_back({{"seed", seed},
                                 {"file", keep_file ? json(file) : json(nullptr)},
                                 {"success", r.success},
                                 {"final_stage", r.final_stage},
                                 {"best_stage", r.best_stage},
                                 {"max_stage", r.max_stage},
                                 {"ticks", r.ticks},
                                 {"ik_failures", r.ik_failures}});
    const auto& ik = r.timing[host::Stage::kIk];
    index["attempts"].back()["costs_s"] = {
        {"wall", r.wall_s},
        {"physics", r.physics_s},
        {"render", r.render_s},
        {"ik", ik.mean() * static_cast<double>(ik.count()) / 1e9},
        {"hdf5_write_thread", r.write_s}};
    json ends = json::object();
    for (const auto& [name, p] : r.objects_end)
      ends[name] = p;
    index["attempts"].back()["objects_end"] = ends;
    save_index(dir, index);
    const double spent =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double per_kept = successes_now > 0 ? spent / successes_now : spent / attempts_now;
    const double left = per_kept * (o.episodes - kept);
    std::cerr << "[" << kept << "/" << o.episodes << "] seed " << seed << ": stage "
              << r.final_stage << "/" << r.max_stage << (r.success ? " ok" : " FAILED")
              << (keep_file ? " -> " + file : std::string(r.success ? "" : " (dropped)")) << ", "
              << static_cast<int>(spent) << " s so far, about " << static_cast<int>(left)
              << " s left\n";
    ++seed;
  }
  int successes = 0, total = 0;
  for (const auto& a : index["attempts"]) {
    ++total;
    successes += a["success"].get<bool>();
  }
  const json report = {{"task", o.task},
                       {"out", dir.string()},
                       {"episodes", kept},
                       {"wanted", o.episodes},
                       {"attempts", total},
                       {"success_rate", total ? static_cast<double>(successes) / total : 0.0},
                       {"interrupted", stop.requested()},
                       {"index", (dir / "index.json").string()}};
  if (o.json) {
    print_json(report);
  } else {
    std::cout << "avaloha collect: " << kept << " of " << o.episodes << " episodes of " << o.task
              << " in " << dir.string() << " (" << successes << "/" << total
              << " attempts succeeded); index: " << (dir / "index.json").string() << "\n";
  }
  if (stop.requested()) return 130;
  return kept >= o.episodes ? 0 : 1;
}

}  // namespace

void register_collect(CLI::App& app) {
  auto o = std::make_shared<CollectOptions>();
  auto* c = app.add_subcommand("collect",
                               "record scripted demonstrations of a task as a dataset folder "
                               "(HDF5 episodes + index.json); resumes where it stopped");
  c->add_option("--task", o->task, "task (peg_insertion, ...)");
  c->add_option("--episodes", o->episodes, "successful episodes wanted")
      ->check(CLI::Range(1, 10000));
  c->add_option("--first-seed", o->first_seed, "seed of the first attempt; later ones count up");
  c->add_option("--max-attempts", o->max_attempts,
                "give up after this many (default 2 x episodes)");
  c->add_option("--out", o->out, "dataset folder");
  c->add_option("--cameras", o->cameras, "HEIGHTxWIDTH of all six cameras, or none");
  c->add_option("--failed", o->failed,
                "failed demonstrations: drop (default) or mark (kept, "
                "success = 0 in the file and the index)")
      ->check(CLI::IsMember({"drop", "mark"}));
  c->add_option("--compression", o->compression, "gzip level of the images")
      ->check(CLI::Range(0, 9));
  c->add_flag("--two-arm", o->two_arm,
              "also write each kept episode re-rendered in the 2-arm scene (four cameras, 14 "
              "joints) to <out>_2arms, for the non-AV camera configurations");
  c->add_flag("--json", o->json, "print the summary as JSON");
  c->callback([o] { run_subcommand("collect", [&] { return collect(*o); }); });
}

}  // namespace avaloha::cli
