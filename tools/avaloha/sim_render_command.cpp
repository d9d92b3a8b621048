// `avaloha sim render`: every camera of a task at a seed as PNG, a contact sheet, and optionally an
// episode as a video.
#include <filesystem>
#include <iostream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "app/episode_media.hpp"
#include "app/run_config.hpp"
#include "common.hpp"
#include "frames.hpp"
#include "sim/renderer.hpp"
#include "sim/world.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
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

// Tiles frames in a grid of `cols`, each labelled with its camera name.
cv::Mat contact_sheet(const std::vector<cv::Mat>& frames, const std::vector<std::string>& names,
                      int cols, const std::string& title) {
  const int rows = (static_cast<int>(frames.size()) + cols - 1) / cols;
  const int w = frames[0].cols, h = frames[0].rows, band = 28;
  cv::Mat sheet(band + rows * h, cols * w, CV_8UC3, cv::Scalar(30, 30, 30));
  cv::putText(sheet, title, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {240, 240, 240}, 1,
              cv::LINE_AA);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const int r = static_cast<int>(i) / cols, c = static_cast<int>(i) % cols;
    frames[i].copyTo(sheet(cv::Rect(c * w, band + r * h, w, h)));
    cv::putText(sheet, names[i], {c * w + 6, band + r * h + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
                {255, 255, 255}, 2, cv::LINE_AA);
    cv::putText(sheet, names[i], {c * w + 6, band + r * h + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
                {20, 20, 20}, 1, cv::LINE_AA);
  }
  return sheet;
}

int run_render(const RenderOptions& o) {
  sim::WorldOptions wo;
  wo.av_arm = !o.two_arm;
  wo.model_dir = o.model_dir;
  sim::World world(o.task, wo);
  world.reset(o.seed);
  sim::Renderer renderer(world.model(), o.width, o.height, sim::parse_gl_backend(o.gl));
  fs::create_directories(o.out);
  const auto& cams = world.camera_names();
  std::vector<std::uint8_t> rgb;
  auto grab = [&](std::size_t c) { return render_bgr(renderer, world.data(), cams[c], rgb); };
  std::vector<cv::Mat> frames;
  json files = json::array();
  for (std::size_t c = 0; c < cams.size(); ++c) {
    frames.push_back(grab(c));
    const auto path = fs::path(o.out) / (cams[c] + "." + o.format);
    cv::imwrite(path.string(), frames.back());
    files.push_back(path.string());
  }
  const std::string title = o.task + "  seed " + std::to_string(o.seed) + "  " +
                            (o.two_arm ? "2-arm scene" : "AV-ALOHA") + "  (" +
                            sim::gl_backend_name(renderer.backend()) + ")";
  const auto sheet_path = fs::path(o.out) / ("contact_sheet." + o.format);
  cv::imwrite(sheet_path.string(), contact_sheet(frames, cams, 2, title));
  json report = {{"task", o.task},
                 {"seed", o.seed},
                 {"cameras", cams},
                 {"files", files},
                 {"contact_sheet", sheet_path.string()},
                 {"gl", sim::gl_backend_name(renderer.backend())}};

  if (o.steps > 0 || !o.actions.empty()) {
    const auto actions = o.actions.empty() ? std::vector<std::vector<double>>{}
                                           : app::read_number_rows(o.actions, world.joint_count());
    const int steps = o.actions.empty() ? o.steps : static_cast<int>(actions.size());
    // Hold: the start pose (arms home, grippers open), until actions are given.
    std::vector<double> hold(world.joint_count());
    world.joint_positions(hold);
    hold[6] = hold[13] = 1.0;
    const auto video_path = fs::path(o.out) / "episode.mp4";
    const double fps = 1.0 / world.control_period();
    cv::VideoWriter video =
        app::open_mp4(video_path.string(), fps, cv::Size(2 * o.width, 28 + 3 * o.height));
    if (!video.isOpened())
      throw sim::SimError("cannot open " + video_path.string() + " for writing");
    int max_stage = 0;
    for (int k = 0; k < steps; ++k) {
      const auto& a = actions.empty() ? hold : actions[static_cast<std::size_t>(k)];
      if (world.set_controls(a) != sim::StepStatus::kOk || world.step() != sim::StepStatus::kOk) {
        std::cerr << "avaloha sim render: step " << k << ": " << world.last_error() << "\n";
        return 1;
      }
      max_stage = std::max(max_stage, world.stage());
      std::vector<cv::Mat> f;
      for (std::size_t c = 0; c < cams.size(); ++c)
        f.push_back(grab(c));
      video.write(contact_sheet(f, cams, 2,
                                o.task + "  step " + std::to_string(k + 1) + "/" +
                                    std::to_string(steps) + "  stage " +
                                    std::to_string(world.stage())));
      if (!o.json && (k + 1) % 25 == 0) {
        std::cerr << "\rrendering step " << k + 1 << "/" << steps << std::flush;
      }
    }
    if (!o.json) std::cerr << "\n";
    report["video"] = video_path.string();
    report["steps"] = steps;
    report["max_stage"] = max_stage;
  }
  if (o.json) {
    print_json(report);
  } else {
    std::cout << "wrote " << cams.size() << " camera images and " << sheet_path.string();
    if (report.contains("video")) std::cout << " and " << report["video"].get<std::string>();
    std::cout << " (" << o.height << "x" << o.width << ", "
              << sim::gl_backend_name(renderer.backend()) << ")\n";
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
      std::cerr << "avaloha sim render: --actions " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace avaloha::cli
