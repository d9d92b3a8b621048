// `avaloha dataset export --format lerobot`: a folder of our episodes as a LeRobot v3.0 dataset;
// `avaloha dataset info DIR`: what a LeRobot v3.0 dataset (ours or anybody's) holds.
#include <cstdio>
#include <iostream>

#include "app/lerobot_dataset.hpp"
#include "app/lerobot_export.hpp"
#include "common.hpp"

namespace avaloha::cli {

namespace {

std::string clock_text(double s) {
  char buf[32];
  const auto t = static_cast<long>(s + 0.5);
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ld h %02ld min", t / 3600, (t % 3600) / 60);
  else if (t >= 60)
    std::snprintf(buf, sizeof buf, "%ld min %02ld s", t / 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%ld s", t);
  return buf;
}

void register_export(CLI::App& dataset) {
  struct Options {
    std::string format, from, out, codec = "av1", task;
    std::vector<std::string> cameras;
    int data_mb = 100, video_mb = 200;
    bool json = false;
  };
  auto o = std::make_shared<Options>();
  auto* e = dataset.add_subcommand(
      "export",
      "write a folder of avaloha episodes as a LeRobot v3.0 dataset (lerobot-train reads it; "
      "docs/DATASETS.md has the mapping); into OUT.partial, renamed to OUT when whole");
  e->add_option("--format", o->format, "the dataset format: lerobot")->required();
  e->add_option("--from", o->from, "a folder of episode_*.hdf5 (avaloha collect, teleop)")
      ->required();
  e->add_option("--out", o->out, "the dataset folder to create (must not exist)")->required();
  e->add_option("--codec", o->codec, "video codec: av1 (LeRobot's default, SVT-AV1) or h264");
  e->add_option("--task", o->task,
                "the task text of every episode (default: each episode's own task name)");
  e->add_option("--cameras", o->cameras,
                "only these cameras, in this order (comma-separated; default: all). lerobot-train "
                "trains on every camera a dataset has: one dataset a camera configuration")
      ->delimiter(',');
  e->add_option("--data-file-mb", o->data_mb, "data files roll over at this size (LeRobot: 100)")
      ->check(CLI::Range(1, 100000));
  e->add_option("--video-file-mb", o->video_mb, "videos roll over at this size (LeRobot: 200)")
      ->check(CLI::Range(1, 100000));
  e->add_flag("--json", o->json, "print the report as JSON");
  e->callback([o] {
    run_subcommand("dataset export", [&] {
      if (o->format != "lerobot")
        throw UsageError("--format '" + o->format + "': the one format is lerobot (LeRobot v3.0)");
      app::LeRobotExportRequest rq;
      rq.from = o->from;
      rq.out = o->out;
      rq.task = o->task;
      rq.cameras = o->cameras;
      rq.data_file_mb = o->data_mb;
      rq.video_file_mb = o->video_mb;
      if (o->codec == "av1")
        rq.video.codec = app::VideoCodec::kAv1;
      else if (o->codec == "h264")
        rq.video.codec = app::VideoCodec::kH264;
      else
        throw UsageError("--codec '" + o->codec + "': av1 or h264");
      const StopOnSignal stop;
      rq.stop = &stop.flag();
      const auto rep = app::export_lerobot(rq, [&](const app::LeRobotExportProgress& p) {
        std::cerr << "[" << p.episode << "/" << p.episodes << "] " << p.frames << " of "
                  << p.total_frames << " frames, " << clock_text(p.elapsed_s) << " so far, about "
                  << clock_text(p.left_s) << " left\n";
      });
      if (rep.restarted)
        std::cerr << "avaloha dataset export: an earlier export of " << o->out
                  << " had stopped; it was started clean\n";
      if (rep.interrupted) {
        std::cerr << "avaloha dataset export: stopped; nothing was left under " << o->out
                  << " (run it again to export)\n";
        return 130;
      }
      if (o->json) {
        print_json(rep.to_json());
      } else {
        std::cout << "avaloha dataset export: " << rep.episodes << " episodes, " << rep.frames
                  << " frames at " << rep.fps << " fps, " << rep.cameras.size() << " cameras ("
                  << o->codec << ") -> " << rep.out << " in " << clock_text(rep.seconds)
                  << "\n  train on it: lerobot-train --dataset.repo_id=local/avaloha "
                     "--dataset.root="
                  << rep.out << " --policy.type=act --policy.push_to_hub=false\n";
      }
      return 0;
    });
  });
}

void register_info(CLI::App& dataset) {
  struct Options {
    std::string dir;
    bool json = false;
  };
  auto o = std::make_shared<Options>();
  auto* i = dataset.add_subcommand(
      "info", "what a LeRobot v3.0 dataset holds: features, episodes, frames, fps, cameras, stats");
  i->add_option("dir", o->dir, "the dataset folder (the one with meta/info.json)")->required();
  i->add_flag("--json", o->json, "print it as JSON");
  i->callback([o] {
    run_subcommand("dataset info", [&] {
      const auto d = app::read_lerobot_dataset(o->dir);
      if (o->json) {
        print_json(d.to_json());
        return 0;
      }
      std::cout << d.dir << ": LeRobot " << d.version << ", " << d.episodes << " episodes, "
                << d.frames << " frames at " << d.fps << " fps, " << d.tasks.size()
                << " task(s), robot " << (d.robot_type.empty() ? "?" : d.robot_type) << "\n";
      for (const auto& f : d.features) {
        std::string shape;
        for (auto s : f.shape)
          shape += (shape.empty() ? "" : "x") + std::to_string(s);
        std::cout << "  " << f.name << ": " << f.dtype << " [" << shape << "]";
        if (f.has_stats) {
          char buf[96];
          std::snprintf(buf, sizeof buf, "  mean[0] %.4g, std[0] %.4g", f.mean_first, f.std_first);
          std::cout << buf;
        }
        std::cout << "\n";
      }
      for (std::size_t t = 0; t < d.tasks.size(); ++t)
        std::cout << "  task " << t << ": " << d.tasks[t] << "\n";
      for (const auto& e : d.episode_rows) {
        std::cout << "  episode " << e.index << ": " << e.length << " frames [" << e.from << ", "
                  << e.to << ")";
        if (!e.sim_task.empty()) std::cout << ", " << e.sim_task;
        if (e.seed >= 0) std::cout << " seed " << e.seed;
        if (e.stage >= 0) std::cout << ", stage " << e.stage;
        std::cout << "\n";
      }
      return 0;
    });
  });
}

}  // namespace

void register_dataset(CLI::App& app) {
  auto* dataset = app.add_subcommand(
      "dataset", "datasets that leave the robot: export to LeRobot v3.0, inspect one");
  dataset->require_subcommand(1);
  register_export(*dataset);
  register_info(*dataset);
}

}  // namespace avaloha::cli
