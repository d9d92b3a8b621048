// `avaloha eval`: ACT checkpoints rolled out in the simulation, each in the host loop with the
// policy controller, on seeded starts that do not overlap the training seeds, in parallel worker
// processes; the paper's stage table (per stage, % of episodes) as markdown, CSV and a plot, and
// videos of the first rollouts.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "app/session.hpp"
#include "common.hpp"
#include "export.hpp"
#include "host/act/policy.hpp"
#include "host/act/policy_controller.hpp"
#include "host/episode_reader.hpp"
#include "sim/task.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct Options {
  std::vector<std::string> checkpoints;
  std::string task = "peg_insertion", out = "out/eval", dataset;
  int episodes = 20, jobs = 2, ticks = 0, videos = 2, threads = 1;
  std::uint64_t seed_start = 1000;
  double ensemble = -1;  // >= 0: temporal ensembling with this coefficient
  int n_action_steps = 0;
  bool json_out = false;
  std::string worker;  // "FIRST:LAST:FILE" (internal: one worker's share)
};

act::ActPolicy load_policy(const std::string& dir, const Options& o) {
  auto p = act::ActPolicy::load(dir);
  try {
    if (o.ensemble >= 0)
      p.set_execution(1, o.ensemble);
    else if (o.n_action_steps > 0)
      p.set_execution(o.n_action_steps, std::nullopt);
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--n-action-steps: ") + e.what());
  }
  return p;
}

json run_episode(const act::ActPolicy& policy, const Options& o, std::uint64_t seed,
                 const std::string& dir, const std::string& video_path) {
  const auto& c = policy.config();
  app::RunConfig rc;
  rc.backend = "sim";
  rc.task = o.task;
  rc.seed = seed;
  rc.two_arm = c.state_dim == 14;  // a 14-joint policy runs in the 2-arm scene (non-AV)
  rc.cameras.render = true;
  rc.cameras.width = c.image_width;
  rc.cameras.height = c.image_height;
  rc.controller.type = "act";
  rc.controller.checkpoint = dir;
  const sim::TaskInfo* task = sim::find_task(o.task);
  if (task == nullptr) throw UsageError("--task " + o.task + ": no such task");
  rc.ticks = o.ticks > 0 ? o.ticks : task->episode_length;
  rc.out.clear();
  const std::string episode_path = video_path.empty() ? "" : video_path + ".hdf5";
  if (!episode_path.empty()) fs::remove(episode_path);
  rc.record.episode = episode_path;
  // The loaded policy, shared by every rollout of this worker.
  act::PolicyController* controller = nullptr;
  app::Session session(rc, "eval seed " + std::to_string(seed), nullptr,
                       [&](const app::ControllerContext& ctx, std::vector<std::shared_ptr<void>>&) {
                         std::vector<std::string> cams;
                         for (auto* cam : ctx.backend.cameras)
                           cams.emplace_back(cam->name());
                         std::vector<int> joints;
                         for (auto* a : ctx.backend.arms)
                           joints.push_back(a->joint_count());
                         auto p = std::make_unique<act::PolicyController>(policy, cams, joints);
                         controller = p.get();
                         return p;
                       });
  const app::RunReport rep = session.run();
  int best = 0;
  for (int st : rep.stages)
    best = std::max(best, st);
  const auto& k = controller->counters();
  json r = {{"seed", seed},
            {"best_stage", best},
            {"final_stage", rep.stage},
            {"ticks", rep.ticks},
            {"stop", host::stop_reason_name(rep.stop)},
            {"inferences", k.inferences},
            {"late_chunks", k.late_chunks},
            {"inference_ms_mean", k.inferences ? k.total_inference_ns / 1e6 / k.inferences : 0.0},
            {"inference_ms_max", k.max_inference_ns / 1e6},
            {"why", controller->why()}};
  if (!rep.episode_path.empty()) {
    const host::EpisodeReader reader(episode_path);
    if (write_camera_video(reader, video_path + ".mp4")) r["video"] = video_path + ".mp4";
  }
  return r;
}

int run_worker(const Options& o) {
  unsigned first = 0, last = 0;
  char file[4096] = {0};
  if (std::sscanf(o.worker.c_str(), "%u:%u:%4095s", &first, &last, file) != 3)
    throw UsageError("--worker FIRST:LAST:FILE");
  act::ActPolicy::set_threads(o.threads);
  std::ofstream out(file, std::ios::app);
  for (std::size_t ci = 0; ci < o.checkpoints.size(); ++ci) {
    const auto policy = load_policy(o.checkpoints[ci], o);
    for (unsigned i = first; i < last; ++i) {
      const auto seed = o.seed_start + i;
      const bool video = ci == 0 && static_cast<int>(i) < o.videos;
      auto r = run_episode(
          policy, o, seed, o.checkpoints[ci],
          video ? (fs::path(o.out) / ("rollout_seed" + std::to_string(seed))).string() : "");
      r["checkpoint"] = ci;
      out << r.dump() << "\n" << std::flush;
    }
  }
  return 0;
}

void plot(const std::vector<std::vector<double>>& pct, const std::vector<std::string>& stage_names,
          const std::vector<std::string>& labels, const std::string& task,
          const std::string& path) {
  const int w = 160 + 110 * static_cast<int>(stage_names.size()), h = 360, base = h - 60, top = 40;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar colours[] = {{180, 110, 30}, {40, 140, 240}, {60, 170, 60}, {160, 60, 160}};
  cv::putText(img, "avaloha eval: " + task + ", % of episodes reaching each stage", {10, 22},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  for (int g = 0; g <= 100; g += 25) {
    const int y = base - (base - top) * g / 100;
    cv::line(img, {60, y}, {w - 10, y}, cv::Scalar(225, 225, 225), 1);
    cv::putText(img, std::to_string(g), {25, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
  }
  const int groups = static_cast<int>(stage_names.size());
  const int bar = std::max(6, 80 / std::max<int>(1, static_cast<int>(pct.size())));
  for (int s = 0; s < groups; ++s) {
    const int x0 = 80 + 110 * s;
    for (std::size_t k = 0; k < pct.size(); ++k) {
      const int y = base - static_cast<int>((base - top) * pct[k][s] / 100.0);
      cv::rectangle(img, {x0 + static_cast<int>(k) * bar, y},
                    {x0 + static_cast<int>(k + 1) * bar - 2, base}, colours[k % 4], cv::FILLED);
    }
    cv::putText(img, stage_names[s], {x0, base + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  for (std::size_t k = 0; k < labels.size() && k < 4; ++k)
    cv::putText(img, labels[k], {80 + 150 * static_cast<int>(k), h - 14}, cv::FONT_HERSHEY_SIMPLEX,
                0.38, colours[k % 4], 1, cv::LINE_AA);
  cv::imwrite(path, img);
}

int run_eval(Options o) {
  if (!o.worker.empty()) return run_worker(o);
  if (o.checkpoints.empty()) throw UsageError("--checkpoint: give one or more checkpoint folders");
  const auto* task = sim::find_task(o.task);
  if (!task) throw UsageError("--task " + o.task + ": use " + std::string(sim::task_names()));
  if (o.episodes <= 0 || o.jobs <= 0) throw UsageError("--episodes and --jobs must be > 0");
  for (auto& c : o.checkpoints) {
    if (fs::is_directory(fs::path(c) / "pretrained_model"))
      c = (fs::path(c) / "pretrained_model").string();
    try {
      const auto p = load_policy(c, o);  // fails here, with the tensor named, not in a worker
      if (p.config().state_dim != 21 && p.config().state_dim != 14)
        throw UsageError(c + ": a " + std::to_string(p.config().state_dim) +
                         "-joint policy; the simulation has 21 joints (3 arms) or 14 (2 arms)");
    } catch (const std::runtime_error& e) {
      throw UsageError(e.what());
    }
  }
  // Evaluation seeds must not be training seeds.
  if (!o.dataset.empty()) {
    std::ifstream in(fs::path(o.dataset) / "index.json");
    if (!in) throw UsageError("--dataset: no index.json in " + o.dataset);
    const auto idx = json::parse(in);
    std::set<std::uint64_t> used;
    for (const auto& a : idx.value("attempts", json::array()))
      used.insert(a.value("seed", std::uint64_t{0}));
    for (int i = 0; i < o.episodes; ++i)
      if (used.count(o.seed_start + static_cast<std::uint64_t>(i)))
        throw UsageError("--seed-start " + std::to_string(o.seed_start) + ": seed " +
                         std::to_string(o.seed_start + i) + " was a training seed in " + o.dataset +
                         "; start past " + std::to_string(*used.rbegin()));
  }
  fs::create_directories(o.out);
  const int jobs = std::min(o.jobs, o.episodes);
  std::vector<pid_t> children;
  std::vector<std::string> files;
  const auto t0 = std::chrono::steady_clock::now();
  for (int j = 0; j < jobs; ++j) {
    const int first = o.episodes * j / jobs, last = o.episodes * (j + 1) / jobs;
    const auto file = (fs::path(o.out) / ("worker_" + std::to_string(j) + ".jsonl")).string();
    fs::remove(file);
    files.push_back(file);
    std::vector<std::string> args = {
        "avaloha",      "eval",
        "--task",       o.task,
        "--out",        o.out,
        "--seed-start", std::to_string(o.seed_start),
        "--ticks",      std::to_string(o.ticks),
        "--videos",     std::to_string(o.videos),
        "--threads",    std::to_string(o.threads),
        "--worker",     std::to_string(first) + ":" + std::to_string(last) + ":" + file};
    if (o.ensemble >= 0)
      args.insert(args.end(), {"--temporal-ensemble", std::to_string(o.ensemble)});
    if (o.n_action_steps > 0)
      args.insert(args.end(), {"--n-action-steps", std::to_string(o.n_action_steps)});
    for (const auto& c : o.checkpoints)
      args.insert(args.end(), {"--checkpoint", c});
    const pid_t pid = fork();
    if (pid == 0) {
      std::vector<char*> argv;
      for (auto& a : args)
        argv.push_back(a.data());
      argv.push_back(nullptr);
      execv("/proc/self/exe", argv.data());
      _exit(127);
    }
    children.push_back(pid);
  }
  const int total = o.episodes * static_cast<int>(o.checkpoints.size());
  auto count_done = [&] {
    int n = 0;
    for (const auto& f : files) {
      std::ifstream in(f);
      for (std::string line; std::getline(in, line);)
        n += !line.empty();
    }
    return n;
  };
  int alive = jobs, failed = 0, shown = -1;
  while (alive > 0) {
    int status = 0;
    const pid_t done = waitpid(-1, &status, WNOHANG);
    if (done > 0) {
      --alive;
      if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) ++failed;
      continue;
    }
    const int n = count_done();
    if (n != shown && !o.json_out) {
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::cerr << "  " << n << "/" << total << " rollouts, " << static_cast<int>(s) << " s"
                << (n > 0 ? ", about " + std::to_string(static_cast<int>(s / n * (total - n))) +
                                " s left"
                          : "")
                << "\n";
      shown = n;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  if (failed) throw std::runtime_error(std::to_string(failed) + " eval worker(s) failed");
  // The paper's table: per checkpoint, the share of episodes whose best stage reached each stage.
  const int stages = task->max_stage;
  std::vector<std::vector<double>> pct(o.checkpoints.size(), std::vector<double>(stages, 0.0));
  std::vector<json> rows;
  for (const auto& f : files) {
    std::ifstream in(f);
    for (std::string line; std::getline(in, line);)
      if (!line.empty()) rows.push_back(json::parse(line));
  }
  for (const auto& r : rows)
    for (int s = 1; s <= stages; ++s)
      if (r["best_stage"].get<int>() >= s)
        pct[r["checkpoint"].get<std::size_t>()][s - 1] += 100.0 / o.episodes;
  std::vector<std::string> names;
  for (const auto& n : task->stage_names)
    names.emplace_back(n);
  std::size_t best = 0;
  for (std::size_t k = 1; k < pct.size(); ++k)
    if (std::lexicographical_compare(pct[best].rbegin(), pct[best].rend(), pct[k].rbegin(),
                                     pct[k].rend()))
      best = k;
  std::ostringstream md, csv;
  md << "| checkpoint |";
  csv << "checkpoint";
  for (const auto& n : names) {
    md << " " << n << " |";
    csv << "," << n;
  }
  md << "\n|---|";
  for (int s = 0; s < stages; ++s)
    md << "---|";
  md << "\n";
  csv << "\n";
  std::vector<std::string> labels;
  for (std::size_t k = 0; k < pct.size(); ++k) {
    const auto label = fs::path(o.checkpoints[k]).parent_path().filename().string();
    labels.push_back(label);
    md << "| " << label << (k == best && pct.size() > 1 ? " (best)" : "") << " |";
    csv << label;
    for (int s = 0; s < stages; ++s) {
      char b[16];
      std::snprintf(b, sizeof b, "%.0f", pct[k][s]);
      md << " " << b << " |";
      csv << "," << b;
    }
    md << "\n";
    csv << "\n";
  }
  std::ofstream(fs::path(o.out) / "stages.md") << md.str();
  std::ofstream(fs::path(o.out) / "stages.csv") << csv.str();
  const auto png = (fs::path(o.out) / "stages.png").string();
  plot(pct, names, labels, o.task, png);
  json videos = json::array();
  double inf_ms = 0;
  int inf_n = 0;
  for (const auto& r : rows) {
    if (r.contains("video")) videos.push_back(r["video"]);
    inf_ms += r["inference_ms_mean"].get<double>();
    ++inf_n;
  }
  json report = {{"task", o.task},
                 {"episodes", o.episodes},
                 {"seeds", {o.seed_start, o.seed_start + o.episodes - 1}},
                 {"stages", names},
                 {"percent", pct},
                 {"checkpoints", o.checkpoints},
                 {"best", o.checkpoints[best]},
                 {"inference_ms_mean", inf_n ? inf_ms / inf_n : 0.0},
                 {"videos", videos},
                 {"table", (fs::path(o.out) / "stages.md").string()},
                 {"plot", png},
                 {"rollouts", rows}};
  std::ofstream(fs::path(o.out) / "eval.json") << report.dump(2) << "\n";
  if (o.json_out) {
    print_json(report);
  } else {
    std::cout << "avaloha eval: " << o.task << ", " << o.episodes << " episodes (seeds "
              << o.seed_start << ".." << o.seed_start + o.episodes - 1 << ") per checkpoint\n"
              << md.str() << "  table, CSV, plot and eval.json in " << o.out << "\n";
    for (const auto& v : videos)
      std::cout << "  video: " << v.get<std::string>() << "\n";
  }
  return 0;
}

}  // namespace

void register_eval(CLI::App& app) {
  auto o = std::make_shared<Options>();
  auto* c = app.add_subcommand("eval", summary("eval"));
  c->add_option("--checkpoint", o->checkpoints,
                "checkpoint folder(s) (pretrained_model/ or its parent); several: the best is "
                "named")
      ->required();
  c->add_option("--task", o->task)->capture_default_str();
  c->add_option("--episodes", o->episodes, "per checkpoint")->capture_default_str();
  c->add_option("--seed-start", o->seed_start, "first evaluation seed")->capture_default_str();
  c->add_option("--dataset", o->dataset, "refuse seeds this dataset was collected with");
  c->add_option("--jobs", o->jobs, "worker processes")->capture_default_str();
  c->add_option("--threads", o->threads, "torch threads per worker")->capture_default_str();
  c->add_option("--ticks", o->ticks, "episode length (0: the task's)")->capture_default_str();
  c->add_option("--videos", o->videos, "rollouts of the first checkpoint saved as video")
      ->capture_default_str();
  c->add_option("--temporal-ensemble", o->ensemble,
                "temporal ensembling with this coefficient (n_action_steps becomes 1)");
  c->add_option("--n-action-steps", o->n_action_steps, "actions played per inference");
  c->add_option("--out", o->out)->capture_default_str();
  c->add_option("--worker", o->worker)->group("");  // internal: one worker's share
  c->add_flag("--json", o->json_out, "print the report as JSON");
  c->callback([o] { run_subcommand("eval", [&] { return run_eval(*o); }); });
}

}  // namespace avaloha::cli
