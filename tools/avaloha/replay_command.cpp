// `avaloha replay`: inspect an episode (length, stage, cameras), replay its actions in the
// simulation and check it reaches the stage it recorded, export its cameras as a video and a
// contact sheet.
#include <filesystem>
#include <iostream>

#include "app/episode_media.hpp"
#include "app/lerobot_dataset.hpp"
#include "app/replay.hpp"
#include "common.hpp"
#include "host/episode_reader.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct ReplayOptions {
  std::string episode, dataset, sim_task;
  std::int64_t seed = -1;
  bool check = false;
  std::string video, sheet;
  int sheet_columns = 8;
  bool json = false;
};

// A LeRobot v3.0 dataset's episode: its actions replayed on the simulation, from the task and
// seed an avaloha export recorded (or --sim-task / --seed for anybody else's dataset).
int replay_lerobot(const ReplayOptions& o) {
  std::int64_t n = -1;
  try {
    std::size_t used = 0;
    n = std::stoll(o.episode, &used);
    if (used != o.episode.size()) n = -1;
  } catch (const std::exception&) {
    n = -1;
  }
  if (n < 0)
    throw UsageError("--episode '" + o.episode +
                     "': with --dataset, an episode's index (0, 1, ...)");
  const auto d = app::read_lerobot_dataset(o.dataset);
  const auto data = app::read_lerobot_episode(d, n);
  const auto& row = d.episode_rows[static_cast<std::size_t>(n)];
  const std::string task = o.sim_task.empty() ? row.sim_task : o.sim_task;
  const std::int64_t seed = o.seed >= 0 ? o.seed : row.seed;
  if (task.empty() || seed < 0)
    throw UsageError(o.dataset + " episode " + o.episode +
                     " does not say which simulated task and seed it starts from (not an avaloha "
                     "export): give --sim-task and --seed");
  const std::string where = o.dataset + " episode " + o.episode;
  json report = {{"dataset", o.dataset}, {"episode", n},
                 {"task", task},         {"seed", seed},
                 {"ticks", data.length}, {"joints", data.action_dim},
                 {"fps", d.fps},         {"recorded_stage", row.stage}};
  int rc = 0;
  if (o.check) {
    auto r = app::replay_actions(task, static_cast<std::uint64_t>(seed), data.action,
                                 data.action_dim, where);
    r.recorded_stage = static_cast<int>(row.stage);
    r.matches = row.stage < 0 || r.final_stage == r.recorded_stage;
    report["replay"] = {{"stop", host::stop_reason_name(r.stop)},
                        {"final_stage", r.final_stage},
                        {"best_stage", r.best_stage},
                        {"matches", r.matches}};
    if (!r.matches) rc = 1;
  }
  if (o.json) {
    print_json(report);
  } else {
    std::cout << where << ": " << task << " seed " << seed << ", " << data.length << " ticks, "
              << data.action_dim << " joints, recorded stage " << row.stage << "\n";
    if (report.contains("replay"))
      std::cout << "  replayed: stage " << report["replay"]["final_stage"].get<int>()
                << (row.stage < 0 ? ""
                    : rc == 0     ? " (matches)"
                                  : " (DIFFERS from the recording)")
                << "\n";
  }
  return rc;
}

int replay(const ReplayOptions& o) {
  if (!o.dataset.empty()) return replay_lerobot(o);
  if (!o.sim_task.empty() || o.seed >= 0)
    throw UsageError("--sim-task and --seed go with --dataset (an HDF5 episode names its own)");
  std::unique_ptr<host::EpisodeReader> ep;
  try {
    ep = std::make_unique<host::EpisodeReader>(o.episode);
  } catch (const std::runtime_error& e) {
    throw UsageError(std::string("--episode: ") + e.what());
  }
  const std::string task = ep->text_attribute("task");
  const auto seed = static_cast<std::uint64_t>(ep->number_attribute("seed", 0));
  const int recorded_stage = static_cast<int>(ep->number_attribute("stage", -1));
  json report = {{"episode", o.episode},
                 {"task", task},
                 {"seed", seed},
                 {"ticks", ep->ticks()},
                 {"joints", ep->joints()},
                 {"cameras", ep->cameras()},
                 {"fps", ep->number_attribute("fps", 0)},
                 {"recorded_stage", recorded_stage},
                 {"success", ep->number_attribute("success", -1)}};
  int rc = 0;
  if (o.check) {
    // The data first: every dataset against the SHA-256 it was recorded with.
    host::EpisodeReader::Checksums sums;
    try {
      sums = ep->verify_checksums();
    } catch (const std::runtime_error& e) {
      std::cerr << "avaloha replay: " << e.what() << "\n";
      return 1;
    }
    report["checksums"] = {{"checked", sums.checked}, {"without", sums.without}};
    const app::ReplayResult r = app::replay_episode(*ep, o.episode);
    report["replay"] = {{"stop", host::stop_reason_name(r.stop)},
                        {"final_stage", r.final_stage},
                        {"best_stage", r.best_stage},
                        {"matches", r.matches}};
    if (!r.matches) rc = 1;
  }
  if (!o.video.empty() || !o.sheet.empty()) {
    if (ep->cameras().empty()) throw UsageError(o.episode + " has no camera images to export");
    if (!o.video.empty()) {
      if (!app::write_camera_video(*ep, o.video))
        throw UsageError("--video: cannot write " + o.video);
      report["video"] = o.video;
    }
    if (!o.sheet.empty()) {
      if (!app::write_contact_sheet(*ep, o.sheet, o.sheet_columns))
        throw UsageError("--sheet: cannot write " + o.sheet);
      report["sheet"] = o.sheet;
    }
  }
  if (o.json) {
    print_json(report);
  } else {
    std::cout << o.episode << ": " << task << " seed " << seed << ", " << ep->ticks() << " ticks, "
              << ep->joints() << " joints, " << ep->cameras().size() << " cameras, recorded stage "
              << recorded_stage << "\n";
    if (report.contains("checksums"))
      std::cout << "  checksums: " << report["checksums"]["checked"].size() << " datasets match"
                << (report["checksums"]["without"].empty()
                        ? std::string()
                        : ", " + std::to_string(report["checksums"]["without"].size()) +
                              " carry none (recorded before checksums)")
                << "\n";
    if (report.contains("replay"))
      std::cout << "  replayed: stage " << report["replay"]["final_stage"].get<int>()
                << (rc == 0 ? " (matches)" : " (DIFFERS from the recording)") << "\n";
    if (report.contains("video")) std::cout << "  video: " << o.video << "\n";
    if (report.contains("sheet")) std::cout << "  contact sheet: " << o.sheet << "\n";
  }
  return rc;
}

}  // namespace

void register_replay(CLI::App& app) {
  auto o = std::make_shared<ReplayOptions>();
  auto* c = app.add_subcommand("replay", summary("replay"));
  c->add_option("--episode", o->episode,
                "an HDF5 episode; with --dataset, an episode's index in that dataset")
      ->required();
  c->add_option("--dataset", o->dataset,
                "a LeRobot v3.0 dataset (avaloha dataset export, or LeRobot's own): replay its "
                "episode --episode N (--check), and say what it holds");
  c->add_option("--sim-task", o->sim_task,
                "with --dataset: the simulated task to replay on (default: what an avaloha export "
                "recorded)");
  c->add_option("--seed", o->seed, "with --dataset: the simulation's seed (default: recorded)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--check", o->check,
              "check every dataset against its recorded SHA-256, replay the actions and compare "
              "the final stage (exit 1 if either differs)");
  c->add_option("--video", o->video, "write all cameras, tiled, as an MP4");
  c->add_option("--sheet", o->sheet, "write a contact sheet PNG (cameras x moments)");
  c->add_option("--sheet-columns", o->sheet_columns, "moments on the contact sheet")
      ->check(CLI::Range(2, 40));
  c->add_flag("--json", o->json, "print the report as JSON");
  c->callback([o] { run_subcommand("replay", [&] { return replay(*o); }); });
}

}  // namespace avaloha::cli
