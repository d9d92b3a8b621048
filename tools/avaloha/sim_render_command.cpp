// `avaloha sim render`: every camera of a task at a seed as PNG, a contact sheet, and optionally an
// episode as a video.
#include <iostream>

#include "app/run_config.hpp"
#include "app/sim_render.hpp"
#include "common.hpp"
#include "sim/task.hpp"
#include "sim/world.hpp"

namespace avaloha::cli {
namespace {

using json = nlohmann::json;

struct RenderOptions {
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  std::string out = "out/render";
  int width = 640;
  int height = 480;
  std::string gl = "auto";
  int steps = 0;
  std::string actions;
  bool two_arm = false;
  std::string model_dir;
  bool json = false;
  std::string format = "png";
};

int run_render(const RenderOptions& o) {
  app::SimRenderRequest q;
  q.task = o.task;
  q.seed = o.seed;
  q.width = o.width;
  q.height = o.height;
  q.gl = app::parse_name<app::GlChoice>(o.gl).value_or(app::GlChoice::kAuto);
  q.two_arm = o.two_arm;
  q.model_dir = o.model_dir;
  q.steps = o.steps;
  q.actions = o.actions;
  q.out = o.out;
  q.format = o.format;
  if (!o.json)
    q.progress = [](int k, int n) {
      std::cerr << "\rrendering step " << k << "/" << n << std::flush;
    };
  const app::SimRenderResult r = app::render_sim(q);
  if (!o.json && r.steps >= 25) std::cerr << "\n";
  json report = {{"task", o.task},
                 {"seed", o.seed},
                 {"cameras", r.cameras},
                 {"files", r.files},
                 {"contact_sheet", r.contact_sheet},
                 {"gl", r.gl}};
  if (!r.video.empty()) {
    report["video"] = r.video;
    report["steps"] = r.steps;
    report["max_stage"] = r.max_stage;
  }
  if (o.json) {
    print_json(report);
  } else {
    std::cout << "wrote " << r.cameras.size() << " camera images and " << r.contact_sheet;
    if (!r.video.empty()) std::cout << " and " << r.video;
    std::cout << " (" << o.height << "x" << o.width << ", " << r.gl << ")\n";
  }
  return 0;
}

}  // namespace

void register_sim_render(CLI::App* simc) {
  auto o = std::make_shared<RenderOptions>();
  auto* render = simc->add_subcommand("render", summary("render"));
  std::vector<std::string> names;
  for (const auto& t : sim::all_tasks())
    names.emplace_back(t.name);
  render->add_option("--task", o->task, "task")->check(CLI::IsMember(names))->capture_default_str();
  render->add_option("--seed", o->seed, "seed of the randomised start")->capture_default_str();
  render->add_option("--out", o->out, "output folder")->capture_default_str();
  render->add_option("--width", o->width, "image width")
      ->check(CLI::Range(16, 1280))
      ->capture_default_str();
  render->add_option("--height", o->height, "image height")
      ->check(CLI::Range(16, 960))
      ->capture_default_str();
  render->add_option("--gl", o->gl, "GL backend")
      ->check(CLI::IsMember({"auto", "egl", "osmesa"}))
      ->capture_default_str();
  render->add_option("--steps", o->steps,
                     "also render this many control steps (holding the start pose) as episode.mp4");
  render->add_option("--actions", o->actions,
                     "CSV of joint targets, one control step per line, rendered as episode.mp4");
  render->add_flag("--two-arm", o->two_arm, "the 2-arm scene without the AV arm");
  render->add_option("--model-dir", o->model_dir, "folder with the MJCF files (default: built-in)");
  render->add_flag("--json", o->json, "print what was written as JSON");
  render->add_option("--format", o->format, "image format")
      ->check(CLI::IsMember({"png", "jpg"}))
      ->capture_default_str();
  render->callback([o] {
    try {
      throw CLI::RuntimeError(run_render(*o));
    } catch (const sim::SimError& e) {
      std::cerr << "avaloha sim render: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    } catch (const app::ConfigError& e) {
      std::cerr << "avaloha sim render: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace avaloha::cli
