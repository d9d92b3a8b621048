// `avaloha sim gaze`: the AV arm follows a sequence of points to watch, as a session on the
// simulation (controller look_at: measured joints -> look-at pose -> DLS tick -> position targets
// -> physics), and shows what the ZED saw: per-point images, a contact sheet, a video, and the
// gaze error of the camera where the physics put it.
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <sstream>

#include "app/episode_media.hpp"
#include "app/gaze.hpp"
#include "app/session.hpp"
#include "common.hpp"
#include "host/episode_reader.hpp"
#include "protocol/robot_description.hpp"
#include "sim/world.hpp"

namespace avaloha::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

struct GazeOptions {
  std::string task = "peg_insertion";
  std::uint64_t seed = 0;
  std::string points = "-0.15,0.05,0.05;0.0,0.2,0.05;0.15,0.05,0.05;0.0,-0.1,0.1";
  double distance = 0.35;
  int steps_per_point = 40;
  std::string out = "out/gaze";
  int width = 320, height = 240;
  std::string gl = "auto";
  bool json = false;
};

std::vector<std::array<double, 3>> parse_points(const std::string& text) {
  std::vector<std::array<double, 3>> pts;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, ';');) {
    const std::vector<double> v = parse_numbers("--points", item);
    if (v.size() != 3) throw UsageError("--points: '" + item + "' is not x,y,z");
    pts.push_back({v[0], v[1], v[2]});
  }
  if (pts.empty()) throw UsageError("--points: give at least one x,y,z (points separated by ';')");
  return pts;
}

// One video frame: the overhead camera and the ZED's left eye (cross at its centre), titled.
cv::Mat frame_at(const host::EpisodeReader& ep, std::int64_t t, const std::string& title,
                 std::vector<std::uint8_t>& rgb) {
  int w = 0, h = 0;
  ep.frame(std::string(protocol::cameras()[0].name), t, rgb, w, h);
  cv::Mat out(h + 28, 2 * w, CV_8UC3, cv::Scalar(30, 30, 30));
  cv::cvtColor(cv::Mat(h, w, CV_8UC3, rgb.data()), out(cv::Rect(0, 28, w, h)), cv::COLOR_RGB2BGR);
  ep.frame(std::string(protocol::eye_camera(protocol::Side::kLeft)->name), t, rgb, w, h);
  cv::Mat zed;
  cv::cvtColor(cv::Mat(h, w, CV_8UC3, rgb.data()), zed, cv::COLOR_RGB2BGR);
  cv::drawMarker(zed, {w / 2, h / 2}, {0, 255, 255}, cv::MARKER_CROSS, 14, 1);
  zed.copyTo(out(cv::Rect(w, 28, w, h)));
  cv::putText(out, title, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {240, 240, 240}, 1, cv::LINE_AA);
  return out;
}

// A session (backend sim, controller look_at on the AV arm, the IK stage's DLS warm-started from
// the measured joints, cameras recorded), then the episode as pictures and gaze errors.
int run_gaze(const GazeOptions& o) {
  const auto points = parse_points(o.points);
  if (!(o.distance > 0) || !std::isfinite(o.distance)) throw UsageError("--distance must be > 0");
  if (o.steps_per_point < 1) throw UsageError("--steps-per-point must be >= 1");
  fs::create_directories(o.out);
  app::RunConfig c;
  c.task = o.task;
  c.seed = o.seed;
  c.cameras.render = true;
  c.cameras.width = o.width;
  c.cameras.height = o.height;
  c.cameras.gl = app::parse_name<app::GlChoice>(o.gl).value_or(app::GlChoice::kAuto);
  c.controller.type = app::ControllerType::kLookAt;
  c.controller.points = points;
  c.controller.ticks_per_point = o.steps_per_point;
  c.controller.distance = o.distance;
  const auto episode_path = fs::path(o.out) / "gaze_episode.hdf5";
  fs::remove(episode_path);
  c.record.episode = episode_path.string();
  c.out = o.out;
  app::Session session(c, "sim gaze");
  const app::RunReport r = session.run();
  if (!r.ok) {
    std::cerr << "avaloha sim gaze: stopped: " << host::stop_reason_name(r.stop) << ": " << r.why
              << r.episode_error << "\n";
    return 1;
  }
  const host::EpisodeReader ep(r.episode_path);
  const auto gaze = app::gaze_errors(ep, points, o.steps_per_point);

  const auto video_path = fs::path(o.out) / "gaze.mp4";
  cv::VideoWriter video = app::open_mp4(video_path.string(), ep.number_attribute("fps", 25.0),
                                        {2 * o.width, o.height + 28});
  if (!video.isOpened()) throw sim::SimError("cannot open " + video_path.string() + " for writing");
  std::vector<std::uint8_t> rgb;
  std::vector<cv::Mat> sheet;
  json report_points = json::array();
  for (std::size_t i = 0; i < gaze.size(); ++i) {
    const auto& g = gaze[i];
    const std::int64_t first = static_cast<std::int64_t>(i) * o.steps_per_point;
    for (std::int64_t t = first; t < first + g.ticks; ++t) {
      std::ostringstream title;
      title << "point " << i + 1 << "/" << points.size() << "  (" << g.point[0] << ", "
            << g.point[1] << ", " << g.point[2] << ")";
      cv::Mat frame = frame_at(ep, t, title.str(), rgb);
      video.write(frame);
      if (t + 1 == first + g.ticks) {
        sheet.push_back(frame);
        cv::imwrite((fs::path(o.out) / ("point_" + std::to_string(i + 1) + ".png")).string(),
                    frame);
      }
    }
    report_points.push_back({{"point", g.point},
                             {"final_gaze_error_rad", g.final_error_rad},
                             {"final_distance_m", g.final_distance_m},
                             {"commanded_gaze_error_rad", g.commanded_error_rad},
                             {"settled_after_steps", g.settled_after_ticks},
                             {"ticks", g.ticks}});
    if (!o.json)
      std::cerr << "point " << i + 1 << "/" << points.size() << ": gaze error " << g.final_error_rad
                << " rad at " << g.final_distance_m
                << " m (commanded pose: " << g.commanded_error_rad
                << " rad; the rest is servo sag)\n";
  }
  cv::Mat grid;
  cv::vconcat(sheet, grid);
  const auto sheet_path = fs::path(o.out) / "gaze_sheet.png";
  cv::imwrite(sheet_path.string(), grid);
  const json report = {{"task", o.task},
                       {"seed", o.seed},
                       {"distance_m", o.distance},
                       {"points", report_points},
                       {"ik_failures", r.json["safety"]["ik_failures"]},
                       {"episode", r.episode_path},
                       {"video", video_path.string()},
                       {"sheet", sheet_path.string()}};
  if (o.json)
    print_json(report);
  else
    std::cout << "wrote " << sheet_path.string() << ", " << video_path.string() << " and "
              << r.episode_path << "\n";
  return 0;
}

}  // namespace

void register_gaze(CLI::App* simc) {
  auto o = std::make_shared<GazeOptions>();
  auto* g = simc->add_subcommand("gaze", summary("gaze"));
  g->add_option("--task", o->task, "task scene")->capture_default_str();
  g->add_option("--seed", o->seed, "seed of the randomised start")->capture_default_str();
  g->add_option("--points", o->points, "points to watch, x,y,z;x,y,z;... (world frame, m)")
      ->capture_default_str();
  g->add_option("--distance", o->distance, "viewing distance [m]")->capture_default_str();
  g->add_option("--steps-per-point", o->steps_per_point, "control steps (0.04 s) per point")
      ->capture_default_str();
  g->add_option("--out", o->out, "output folder")->capture_default_str();
  g->add_option("--width", o->width, "image width")
      ->check(CLI::Range(16, 1280))
      ->capture_default_str();
  g->add_option("--height", o->height, "image height")
      ->check(CLI::Range(16, 960))
      ->capture_default_str();
  g->add_option("--gl", o->gl, "GL backend")->check(CLI::IsMember({"auto", "egl", "osmesa"}));
  g->add_flag("--json", o->json, "print the report as JSON");
  g->callback([o] {
    try {
      throw CLI::RuntimeError(run_gaze(*o));
    } catch (const sim::SimError& e) {
      std::cerr << "avaloha sim gaze: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    } catch (const UsageError& e) {
      std::cerr << "avaloha sim gaze: " << e.what() << "\n";
      throw CLI::RuntimeError(2);
    }
  });
}

}  // namespace avaloha::cli
