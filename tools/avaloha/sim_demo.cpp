// `avaloha demo`: the main job. One scripted demonstration with active vision on the embedded
// simulation (peg insertion by default): the two arms grasp, lift and insert through the loop's
// IK stage while the AV arm watches; six cameras recorded as an HDF5 episode, then a video and a
// contact sheet of them, the stage reached and the loop's timing report.
#include <filesystem>
#include <iostream>

#include "app/episode_media.hpp"
#include "app/scripted_episode.hpp"
#include "app/timing_report.hpp"
#include "common.hpp"
#include "sim/scripted.hpp"
#include "sim/task.hpp"
#include "sim_demo.hpp"

namespace avaloha::cli {

namespace fs = std::filesystem;
using json = nlohmann::json;

int run_sim_demo(const SimDemoOptions& o) {
  if (!sim::has_demonstrator(o.task))
    throw UsageError("--task " + o.task + ": no scripted demonstrator for it yet");
  fs::create_directories(o.out);
  int n = 0;
  while (fs::exists(fs::path(o.out) / ("episode_" + std::to_string(n) + ".hdf5")))
    ++n;
  const std::string stem = "episode_" + std::to_string(n);
  const auto episode = fs::path(o.out) / (stem + ".hdf5");
  std::cout << "avaloha demo: " << o.task << ", seed " << o.seed << ", six cameras at " << o.height
            << "x" << o.width << " -- the scripted demonstration runs in the host "
            << "loop, lockstep with MuJoCo (about " << (o.width * o.height > 100000 ? "15" : "5")
            << " s)\n"
            << std::flush;
  app::EpisodeRequest req;
  req.task = o.task;
  req.seed = o.seed;
  req.width = o.width;
  req.height = o.height;
  req.episode_path = episode.string();
  const app::EpisodeResult r = app::run_scripted_episode(req);
  if (!r.completed || !r.saved) {
    std::cerr << "avaloha demo: the episode did not complete: " << r.stop << " " << r.why << "\n";
    return 1;
  }
  std::cout << "avaloha demo: writing the video and the contact sheet\n" << std::flush;
  const host::EpisodeReader reader(episode.string());
  const auto video = fs::path(o.out) / (stem + "_cameras.mp4");
  const auto sheet = fs::path(o.out) / (stem + "_sheet.png");
  const bool video_ok = app::write_camera_video(reader, video.string());
  const bool sheet_ok = app::write_contact_sheet(reader, sheet.string(), 10);

  const json stages = app::stages_json(r.timing);
  const double sim_s = static_cast<double>(r.ticks) * 0.04;
  const json report = {{"task", o.task},
                       {"seed", o.seed},
                       {"ticks", r.ticks},
                       {"stage", r.final_stage},
                       {"max_stage", r.max_stage},
                       {"success", r.success},
                       {"episode", episode.string()},
                       {"video", video_ok ? video.string() : ""},
                       {"contact_sheet", sheet_ok ? sheet.string() : ""},
                       {"ik_solves", r.safety.ik_solves},
                       {"ik_failures", r.safety.ik_failures},
                       {"physics_s", r.physics_s},
                       {"render_s", r.render_s},
                       {"hdf5_write_s", r.write_s},
                       {"simulated_s", sim_s},
                       {"stages", stages}};
  std::ofstream(fs::path(o.out) / (stem + "_report.json")) << report.dump(2) << "\n";
  if (o.json) {
    print_json(report);
    return r.success ? 0 : 1;
  }
  const sim::TaskInfo* task = sim::find_task(o.task);
  const std::string last_stage =
      task ? std::string(task->stage_names[static_cast<std::size_t>(task->max_stage - 1)]) : "";
  std::cout << "\nstage reached: " << r.final_stage << " of " << r.max_stage
            << (r.success ? " (" + last_stage + ") -- the task's full success"
                          : " -- not the full stage")
            << "\n";
  std::cout << "loop timing:\n";
  app::print_stages(std::cout, r.timing);
  std::cout << "  (wait = the simulation stepping and rendering six cameras; physics "
            << r.physics_s << " s, rendering " << r.render_s << " s for " << sim_s
            << " s simulated)\n\n";
  std::cout << "outputs in " << o.out << ":\n"
            << "  " << episode.string() << "  the episode (ALOHA HDF5: qpos, qvel, action, six "
            << "cameras)\n"
            << "  " << video.string() << "  all six cameras, tiled, as the episode ran\n"
            << "  " << sheet.string() << "  contact sheet: cameras (rows) x moments (columns)\n"
            << "  " << (fs::path(o.out) / (stem + "_report.json")).string()
            << "  stage, timing, costs\n"
            << "check it: avaloha replay --check --episode " << episode.string() << "\n";
  return r.success ? 0 : 1;
}

}  // namespace avaloha::cli
