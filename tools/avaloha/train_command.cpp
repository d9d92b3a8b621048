// `avaloha train`: ACT on a dataset folder of our episodes, for one of the paper's camera
// configurations; checkpoints in LeRobot's layout, progress with loss and steps/s, resume, Ctrl-C
// saves a checkpoint before it stops.
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>

#include "app/folder_lock.hpp"
#include "app/lerobot_training_set.hpp"
#include "common.hpp"
#include "host/act/policy.hpp"
#include "host/act/train.hpp"
#include "train_command.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using Options = TrainOptions;

std::string duration(double s) {
  char b[32];
  if (s >= 3600)
    std::snprintf(b, sizeof b, "%.1f h", s / 3600);
  else if (s >= 60)
    std::snprintf(b, sizeof b, "%.0f min", s / 60);
  else
    std::snprintf(b, sizeof b, "%.0f s", s);
  return b;
}

int run_train(const Options& o) {
  if (o.trainer == "lerobot") return run_lerobot_trainer(o);
  int height = 0, width = 0;
  if (std::sscanf(o.image.c_str(), "%dx%d", &height, &width) != 2 || height < 32 || width < 32)
    throw UsageError("--image must be HxW, at least 32x32 (e.g. 96x128 or 240x320)");
  std::vector<std::string> cameras;
  try {
    cameras = act::cameras_of_configuration(o.cameras);
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--cameras: ") + e.what());
  }
  if (o.dataset.empty()) throw UsageError("--dataset: give the folder avaloha collect wrote");
  if (!(o.lr > 0 && o.lr_backbone >= 0)) throw UsageError("--lr must be > 0, --lr-backbone >= 0");
  if (o.steps <= 0 || o.batch <= 0 || o.chunk <= 0)
    throw UsageError("--steps, --batch and --chunk must be > 0");
  const bool resuming = o.resume && !act::last_checkpoint(o.out).empty();
  act::ActPolicy::set_threads(o.threads);
  if (!o.json_out)
    std::cerr << "loading " << o.dataset << " (" << o.cameras << ": " << cameras.size()
              << " cameras at " << width << "x" << height << ")\n";
  act::Dataset data;
  const auto shown = [&](int done, int total) {
    if (!o.json_out) std::cerr << "\r  " << done << "/" << total << std::flush;
  };
  // A LeRobot v3.0 dataset (meta/info.json) or a folder of our HDF5 episodes; several folders
  // (--add-dataset) make one training set.
  const auto load = [&](const std::string& dir) {
    return app::is_lerobot_dataset(dir)
               ? app::load_lerobot_training_set(dir, cameras, height, width, o.max_episodes, shown)
               : act::load_dataset(dir, cameras, height, width, o.max_episodes, shown);
  };
  try {
    data = load(o.dataset);
    for (const auto& dir : o.more_datasets) {
      act::Dataset more = load(dir);
      if (more.state_dim != data.state_dim)
        throw UsageError("--add-dataset " + dir + " has " + std::to_string(more.state_dim) +
                         " joints, --dataset " + std::to_string(data.state_dim) + ": one robot");
      for (auto& e : more.episodes)
        data.episodes.push_back(std::move(e));
    }
  } catch (const std::runtime_error& e) {
    throw UsageError(e.what());
  }
  if (!o.json_out) std::cerr << "\n";
  const bool av = act::configuration_uses_av(o.cameras);
  if (!av && data.state_dim == 21)
    throw UsageError("--cameras " + o.cameras +
                     " is a 2-arm configuration (14 joints, as the paper trains it): use the "
                     "re-rendered dataset (" +
                     o.dataset + "_2arms, from avaloha collect --two-arm)");
  if (av && data.state_dim != 21)
    throw UsageError("--cameras " + o.cameras + " needs the 3-arm dataset (21 joints); " +
                     o.dataset + " has " + std::to_string(data.state_dim));
  act::ActConfig c;
  try {
    c = act::preset(o.preset);
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--preset ") + e.what());
  }
  c.state_dim = data.state_dim;
  c.action_dim = data.action_dim;
  c.chunk_size = c.n_action_steps = o.chunk;
  c.cameras = cameras;
  c.image_height = height;
  c.image_width = width;
  c.lr = o.lr;
  c.lr_backbone = o.lr_backbone;
  if (!o.backbone_weights.empty()) c.frozen_backbone_norm = true;
  if (o.backbone_norm == "frozen" || o.backbone_norm == "learned")
    c.frozen_backbone_norm = o.backbone_norm == "frozen";
  else if (!o.backbone_norm.empty())
    throw UsageError("--backbone-norm " + o.backbone_norm + ": use frozen or learned");
  if (o.dropout >= 0) c.dropout = o.dropout;
  try {
    c.validate();
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  auto policy = act::ActPolicy::create(c, act::compute_stats(data), o.seed, o.backbone_weights);
  act::TrainOptions t;
  try {
    act::ranks_from_environment(t);  // srun, torchrun or any launcher that sets them
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  // One training per folder: a second would write the same checkpoints (rank 0 writes; the
  // other ranks of this run share the folder).
  std::optional<app::FolderLock> lock;
  if (t.rank == 0) lock.emplace(o.out, ".train.lock", "trained by another avaloha train");
  if (o.batch % t.world != 0)
    throw UsageError("--batch " + std::to_string(o.batch) + " is not divisible by the " +
                     std::to_string(t.world) + " ranks (each computes batch / ranks)");
  const bool quiet = o.json_out || t.rank != 0;  // one rank speaks
  t.steps = o.steps;
  t.batch = o.batch;
  t.seed = o.seed;
  t.checkpoint_every = o.checkpoint_every;
  t.log_every = o.log_every;
  t.out = o.out;
  t.resume = o.resume;
  t.device = o.device;
  t.threads = o.threads;
  t.labels = o.labels == "all"        ? act::Labels::kAll
             : o.labels == "weighted" ? act::Labels::kWeighted
                                      : act::Labels::kOperator;
  t.policy_weight = o.policy_weight;
  if (!quiet)
    std::cerr << (resuming ? "resuming " + act::last_checkpoint(o.out) : "new model") << ": "
              << policy.parameter_count() << " parameters, " << data.episodes.size()
              << " episodes, " << data.frames() << " frames, preset " << o.preset
              << (t.world > 1 ? ", " + std::to_string(t.world) + " ranks" : std::string()) << "\n";
  const auto why_not = policy.lerobot_incompatibility();
  if (!why_not.empty() && !quiet)
    std::cerr << "note: LeRobot cannot load these checkpoints: " << why_not
              << ". They are written with \"type\": \"avaloha_act\" so LeRobot says so by name; "
                 "--preset compact or lerobot gives checkpoints LeRobot loads\n";
  StopOnSignal stop;
  std::vector<json> log;
  const auto r = act::train(
      policy, data, t,
      [&](const act::TrainProgress& p) {
        log.push_back({{"step", p.step},
                       {"loss", p.loss},
                       {"l1", p.l1},
                       {"kl", p.kl},
                       {"steps_per_s", p.steps_per_s}});
        if (quiet) return;
        char line[200];
        std::snprintf(line, sizeof line,
                      "step %d/%d  loss %.4f (l1 %.4f, kl %.4f)  %.2f steps/s  %.1f samples/s  %s "
                      "left\n",
                      p.step, p.steps, p.loss, p.l1, p.kl, p.steps_per_s, p.samples_per_s,
                      duration(p.seconds_left).c_str());
        std::cerr << line;
      },
      &stop.flag());
  std::int64_t corrected = 0;  // ticks an operator or the demonstrator commanded
  for (const auto& e : data.episodes)
    for (auto w : e.intervention)
      corrected += w;
  json out = {{"dataset", o.dataset},
              {"add_datasets", o.more_datasets},
              {"labels", o.labels},
              {"corrected_ticks", corrected},
              {"cameras", o.cameras},
              {"preset", o.preset},
              {"parameters", policy.parameter_count()},
              {"episodes", data.episodes.size()},
              {"frames", data.frames()},
              {"first_step", r.first_step},
              {"last_step", r.last_step},
              {"loss", r.loss},
              {"l1", r.l1},
              {"step_ms", r.step_ms},
              {"samples_per_s", r.step_ms > 0 ? o.batch * 1e3 / r.step_ms : 0.0},
              {"checkpoint", r.checkpoint},
              {"lerobot_loadable", why_not.empty()},
              {"stopped", r.stopped},
              {"log", log}};
  if (t.rank != 0) return 0;  // rank 0 writes the log and speaks for all
  out["ranks"] = t.world;
  fs::create_directories(o.out);
  {
    std::ofstream log_file(fs::path(o.out) / "train_log.json");
    log_file << out.dump(2) << "\n";
    log_file.close();
    if (!log_file)
      throw std::runtime_error("could not write " + (fs::path(o.out) / "train_log.json").string() +
                               " (disk full?); the checkpoints are whole: " + r.checkpoint);
  }
  if (o.json_out) {
    print_json(out);
  } else {
    std::cout << "avaloha train: steps " << r.first_step << " -> " << r.last_step << ", loss "
              << r.loss << " (l1 " << r.l1 << "), " << r.step_ms << " ms/step"
              << (r.stopped ? ", stopped by Ctrl-C" : "") << "\n  checkpoint: " << r.checkpoint
              << "\n  log: " << (fs::path(o.out) / "train_log.json").string() << "\n";
  }
  return 0;
}

}  // namespace

void register_train(CLI::App& app) {
  auto o = std::make_shared<Options>();
  auto* c = app.add_subcommand("train", summary("train"));
  c->add_option("--dataset", o->dataset,
                "folder with episode_*.hdf5 (and index.json), or a LeRobot v3.0 dataset "
                "(meta/info.json: avaloha dataset export, or LeRobot's own)")
      ->required();
  c->add_option("--add-dataset", o->more_datasets,
                "another folder of episodes in the same training set (repeatable): DAgger's "
                "rounds (avaloha collect --dagger) beside the demonstrations");
  c->add_option("--labels", o->labels,
                "which ticks of an episode with intervention flags are targets: operator "
                "(default: the operator's or demonstrator's, as HG-DAgger), all, or weighted "
                "(the policy's at --policy-weight); a demonstration's are all")
      ->check(CLI::IsMember({"operator", "all", "weighted"}))
      ->capture_default_str();
  c->add_option("--policy-weight", o->policy_weight,
                "--labels weighted: the L1 weight of the policy's own ticks")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  c->add_option("--cameras", o->cameras,
                "AV, AV+Static, AV+Wrist, AV+Static+Wrist (3-arm data, 21 joints), Static, "
                "Static+Wrist, Wrist (2-arm re-render, 14)")
      ->capture_default_str();
  c->add_option("--out", o->out, "output folder")->capture_default_str();
  c->add_option(
       "--preset", o->preset,
       "model size: lerobot (the paper's: d 512, ResNet-18), compact (d 256, ResNet-18; LeRobot "
       "loads it), small (d 256, ResNet-18 at width 32; avaloha only), tiny (tests; avaloha only)")
      ->capture_default_str();
  c->add_option("--image", o->image, "model input HxW; frames are resized at load")
      ->capture_default_str();
  c->add_option("--steps", o->steps)->capture_default_str();
  c->add_option("--batch", o->batch)->capture_default_str();
  c->add_option("--chunk", o->chunk, "chunk size (actions per prediction)")->capture_default_str();
  c->add_option("--lr", o->lr, "AdamW learning rate (the paper: 1e-5)")->capture_default_str();
  c->add_option("--lr-backbone", o->lr_backbone)->capture_default_str();
  c->add_option("--seed", o->seed)->capture_default_str();
  c->add_option("--checkpoint-every", o->checkpoint_every)->capture_default_str();
  c->add_option("--log-every", o->log_every)->capture_default_str();
  c->add_option("--max-episodes", o->max_episodes, "use at most this many (0: all)");
  c->add_flag("--resume", o->resume, "continue from OUT/checkpoints/last");
  c->add_option("--device", o->device, "cpu, or cuda with a CUDA build of libtorch")
      ->capture_default_str();
  c->add_option("--threads", o->threads, "torch intra-op threads")->capture_default_str();
  c->add_option("--dropout", o->dropout, "dropout of the transformer (the preset's: 0.1)");
  c->add_option("--backbone-norm", o->backbone_norm,
                "frozen (LeRobot's with ImageNet weights) or learned (the presets trained from "
                "scratch); several ranks with learned batch norm each use their own share's "
                "statistics");
  c->add_option("--backbone-weights", o->backbone_weights,
                "safetensors of torchvision resnet18 names to start the backbone from");
  c->add_option("--trainer", o->trainer,
                "avaloha (ours, libtorch here) or lerobot: LeRobot's lerobot-train with the same "
                "hyper-parameters, on the episodes exported with the configuration's cameras")
      ->check(CLI::IsMember({"avaloha", "lerobot"}));
  c->add_option("--lerobot-train", o->lerobot_train,
                "with --trainer lerobot: the command (default lerobot-train on PATH; e.g. "
                "\"/opt/conda/envs/lerobot/bin/lerobot-train\")");
  c->add_option("--lerobot-arg", o->lerobot_args,
                "with --trainer lerobot: one more lerobot-train argument, appended (repeatable)");
  c->add_option("--codec", o->codec, "with --trainer lerobot: the export's video codec")
      ->check(CLI::IsMember({"av1", "h264"}));
  c->add_flag("--dry-run", o->dry_run,
              "with --trainer lerobot: print the lerobot-train command, run nothing");
  c->add_flag("--json", o->json_out, "print the result as JSON");
  c->callback([o] { run_subcommand("train", [&] { return run_train(*o); }); });
}

}  // namespace avaloha::cli
