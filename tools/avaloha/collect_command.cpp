// `avaloha collect`: scripted demonstrations recorded as a dataset folder: one HDF5 episode per
// kept demonstration, index.json with every attempt's seed, outcome and stage, progress with an
// estimate of the time left, and resume after an interruption without losing or repeating one.
#include <chrono>
#include <iostream>

#include "app/controller_registry.hpp"
#include "app/dataset.hpp"
#include "app/episode_formats.hpp"
#include "common.hpp"

namespace avaloha::cli {
namespace {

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
  std::string format = "hdf5", codec = "h264", task_text;
  bool json = false;
  bool dagger = false;
  std::string checkpoint;
  double stall_s = app::DaggerConfig{}.stall_s, lost_s = app::DaggerConfig{}.lost_s;
  std::int64_t max_ticks = 1500;
  std::vector<std::string> match;
};

int collect(const CollectOptions& o) {
  const auto format =
      app::parse_name<app::RecordFormat>(o.format).value_or(app::RecordFormat::kHdf5);
  // LeRobot's videos are encoded with FFmpeg's libraries, which avaloha-media links.
  if (!app::has_episode_format(format)) return exec_program(Program::kMedia);
  if (!o.checkpoint.empty() && !o.dagger)
    throw app::ConfigError("--checkpoint drives DAgger episodes: give --dagger with it");
  // The policy runs on libtorch, which avaloha-learn links.
  if (!o.checkpoint.empty() && !app::has_controller(app::ControllerType::kAct))
    return exec_program(Program::kLearn);
  app::CollectRequest q;
  if (o.dagger) {
    q.dagger = app::DaggerConfig{o.stall_s, o.lost_s};
    q.driver = o.checkpoint;
    q.max_ticks = o.max_ticks;
  }
  q.match = o.match;
  q.format = format;
  q.codec = o.codec;
  q.task_text = o.task_text;
  q.task = o.task;
  q.episodes = o.episodes;
  q.first_seed = o.first_seed;
  q.max_attempts = o.max_attempts;
  q.out = o.out;
  q.cameras = o.cameras;
  q.keep_failed = o.failed == "mark";
  q.two_arm = o.two_arm;
  q.compression = o.compression;
  const StopOnSignal stop;
  q.stop = &stop.flag();
  const auto t0 = std::chrono::steady_clock::now();
  int attempts_now = 0, successes_now = 0;
  const auto progress = [&](const app::CollectAttempt& a) {
    const auto& r = a.result;
    ++attempts_now;
    successes_now += r.success;
    const double spent =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double per_kept = successes_now > 0 ? spent / successes_now : spent / attempts_now;
    std::cerr << "[" << a.kept << "/" << o.episodes << "] seed " << r.seed << ": stage "
              << r.final_stage << "/" << r.max_stage << (r.success ? " ok" : " FAILED")
              << (!a.file.empty() ? " -> " + a.file : std::string(r.success ? "" : " (dropped)"))
              << (o.match.empty() ? std::string() : ", " + std::to_string(a.kept_ticks) + " ticks")
              << ", " << static_cast<int>(spent) << " s so far, about "
              << static_cast<int>(per_kept * (o.episodes - a.kept)) << " s left\n";
  };
  const auto report = app::collect_dataset(q, progress, [&](int kept) {
    std::cerr << "avaloha collect: resuming " << o.out << ": " << kept << " of " << o.episodes
              << " episodes already there\n";
  });
  if (report.interrupted) std::cerr << "avaloha collect: stopped; the next run resumes here\n";
  if (report.target_ticks >= 0)
    std::cerr << "avaloha collect: " << report.kept_ticks << " ticks demonstrated of the "
              << report.target_ticks << " --match-ticks asks"
              << (report.done() ? "" : ": raise --episodes or --max-attempts") << "\n";
  if (o.json) {
    print_json(report.to_json(o.task, o.out));
  } else {
    std::cout << "avaloha collect: " << report.kept << " of " << o.episodes << " episodes of "
              << o.task << " in " << o.out << " (" << report.successes << "/" << report.attempts
              << " attempts succeeded); index: " << report.index_path << "\n";
  }
  if (report.interrupted) return 130;
  return report.done() ? 0 : 1;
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
  c->add_option("--format", o->format,
                "hdf5 (default: an HDF5 episode per demonstration) or lerobot (--out is one "
                "LeRobot v3.0 dataset, each kept episode appended while it is recorded)")
      ->check(CLI::IsMember({"hdf5", "lerobot"}));
  c->add_option("--codec", o->codec,
                "lerobot: the videos' codec, h264 (default: keeps up live) or av1 (LeRobot's "
                "default, a third as fast)")
      ->check(CLI::IsMember({"h264", "av1"}));
  c->add_option("--task-text", o->task_text,
                "lerobot: the episodes' task text (default: the task's name)");
  c->add_flag(
      "--dagger", o->dagger,
      "DAgger episodes: --checkpoint's policy drives and the demonstrator takes the "
      "robot over when no stage is gained for --stall-s or one is lost for --lost-s, "
      "and hands back one stage beyond the policy's best; /observations/intervention says who "
      "commanded (without --checkpoint the robot holds and the demonstrator does it all)");
  c->add_option("--checkpoint", o->checkpoint, "--dagger: the ACT checkpoint that drives")
      ->check(CLI::ExistingPath);
  c->add_option("--stall-s", o->stall_s, "--dagger: seconds without stage progress (6)")
      ->check(CLI::Range(0.1, 600.0));
  c->add_option("--lost-s", o->lost_s, "--dagger: seconds a reached stage may be lost (0.5)")
      ->check(CLI::Range(0.0, 60.0));
  c->add_option("--max-ticks", o->max_ticks, "--dagger: the longest episode, in ticks (1500)")
      ->check(CLI::Range(100, 1000000));
  c->add_option("--match-ticks", o->match,
                "collect demonstrations until their ticks reach the ticks an expert demonstrated "
                "in this folder (every tick of a demonstration, the demonstrator's of a DAgger "
                "episode); repeat to add folders; --episodes is then a cap. Behaviour cloning at "
                "the same demonstrated ticks as DAgger rounds")
      ->check(CLI::ExistingDirectory);
  c->add_flag("--json", o->json, "print the summary as JSON");
  c->callback([o] { run_subcommand("collect", [&] { return collect(*o); }); });
}

}  // namespace avaloha::cli
