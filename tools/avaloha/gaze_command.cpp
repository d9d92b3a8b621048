// `avaloha sim gaze`: the AV arm follows a sequence of points to watch in the simulation, closed
// loop at the control rate (measured joints -> look-at pose -> DLS tick -> position targets ->
// physics), and shows what the ZED saw: per-point images, a contact sheet, a video, and the gaze
// error of the camera where the physics put it.
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <sstream>

#include "common.hpp"
#include "export.hpp"
#include "frames.hpp"
#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "sim/renderer.hpp"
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

std::vector<Eigen::Vector3d> parse_points(const std::string& text) {
  std::vector<Eigen::Vector3d> pts;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, ';');) {
    const std::vector<double> v = parse_numbers("--points", item);
    if (v.size() != 3) throw UsageError("--points: '" + item + "' is not x,y,z");
    pts.emplace_back(v[0], v[1], v[2]);
  }
  if (pts.empty()) throw UsageError("--points: give at least one x,y,z (points separated by ';')");
  return pts;
}

int run_gaze(const GazeOptions& o) {
  const auto points = parse_points(o.points);
  if (!(o.distance > 0) || !std::isfinite(o.distance)) throw UsageError("--distance must be > 0");
  if (o.steps_per_point < 1) throw UsageError("--steps-per-point must be >= 1");
  sim::World world(o.task);
  world.reset(o.seed);
  sim::Renderer renderer(world.model(), o.width, o.height, sim::parse_gl_backend(o.gl));
  fs::create_directories(o.out);

  const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
  const kin::DlsIk ik(chain);

  std::vector<double> joints(world.joint_count()), controls(world.joint_count());
  world.joint_positions(joints);
  controls = joints;
  controls[6] = controls[13] = 1.0;  // grippers open, arms hold their start

  std::vector<std::uint8_t> rgb;
  auto grab = [&](std::string_view cam) { return render_bgr(renderer, world.data(), cam, rgb); };
  // The physical gaze: the camera pose at the joints the physics reached (our FK equals MuJoCo's
  // to 1e-9, test_kin_vs_mujoco; MuJoCo's own site pose is one substep stale after mj_step).
  auto measured = [&] {
    world.joint_positions(joints);
    kin::JointVector q(7);
    for (int j = 0; j < 7; ++j)
      q[j] = joints[14 + j];
    return q;
  };
  auto gaze_error = [&](const Eigen::Vector3d& p, double& dist) {
    const kin::Pose cam = chain.fk(measured(), chain.ee_frame());
    const Eigen::Vector3d to = p - cam.pos;
    dist = to.norm();
    return std::acos(std::clamp(cam.rot.col(0).dot(to) / dist, -1.0, 1.0));
  };

  const auto video_path = fs::path(o.out) / "gaze.mp4";
  cv::VideoWriter video =
      open_mp4(video_path.string(), 1.0 / world.control_period(), {2 * o.width, o.height + 28});
  if (!video.isOpened()) throw sim::SimError("cannot open " + video_path.string() + " for writing");

  json report_points = json::array();
  std::vector<cv::Mat> sheet;
  std::vector<std::string> labels;
  int point_index = 0;
  for (const Eigen::Vector3d& p : points) {
    ++point_index;
    int settled_at = -1, converged = 0;
    double err = 0, dist = 0, commanded_err = 0;
    // The goal is placed once per point, from where the camera is when the point is given: any
    // pose on the sphere around the point watches it, and re-deriving the goal from the moving
    // camera every tick lets it wander round that sphere.
    const auto goal = kin::look_at(chain.fk(measured(), chain.ee_frame()), p, o.distance);
    if (!goal) throw sim::SimError("look-at failed for a point");
    for (int k = 0; k < o.steps_per_point; ++k) {
      // Warm-started from the measured joints, as the paper's simulation does.
      const kin::JointVector q = measured();
      kin::JointVector q_cmd(7);
      const kin::IkStatus st = ik.solve(*goal, q, q_cmd);
      if (st.outcome == kin::IkOutcome::kRejected)
        throw sim::SimError(std::string("IK rejected its input: ") +
                            kin::ik_input_error_name(st.error));
      converged += st.converged();
      {
        const kin::Pose c = chain.fk(q_cmd, chain.ee_frame());
        commanded_err =
            std::acos(std::clamp(c.rot.col(0).dot((p - c.pos).normalized()), -1.0, 1.0));
      }
      for (int j = 0; j < 7; ++j)
        controls[14 + j] = q_cmd[j];
      if (world.set_controls(controls) != sim::StepStatus::kOk ||
          world.step() != sim::StepStatus::kOk) {
        std::cerr << "avaloha sim gaze: step " << world.step_count() << ": " << world.last_error()
                  << "\n";
        return 1;
      }
      err = gaze_error(p, dist);
      if (err < 0.02 && settled_at < 0) settled_at = k + 1;
      if (err >= 0.02) settled_at = -1;
      cv::Mat frame(o.height + 28, 2 * o.width, CV_8UC3, cv::Scalar(30, 30, 30));
      grab("overhead_cam").copyTo(frame(cv::Rect(0, 28, o.width, o.height)));
      cv::Mat zed = grab("zed_cam_left");
      cv::drawMarker(zed, {o.width / 2, o.height / 2}, {0, 255, 255}, cv::MARKER_CROSS, 14, 1);
      zed.copyTo(frame(cv::Rect(o.width, 28, o.width, o.height)));
      std::ostringstream title;
      title << "point " << point_index << "/" << points.size() << "  (" << p.x() << ", " << p.y()
            << ", " << p.z() << ")  gaze error " << std::fixed << std::setprecision(3) << err
            << " rad";
      cv::putText(frame, title.str(), {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {240, 240, 240}, 1,
                  cv::LINE_AA);
      video.write(frame);
      if (k + 1 == o.steps_per_point) {
        sheet.push_back(frame);
        cv::imwrite((fs::path(o.out) / ("point_" + std::to_string(point_index) + ".png")).string(),
                    frame);
      }
    }
    report_points.push_back({{"point", {p.x(), p.y(), p.z()}},
                             {"final_gaze_error_rad", err},
                             {"final_distance_m", dist},
                             {"commanded_gaze_error_rad", commanded_err},
                             {"settled_after_steps", settled_at},
                             {"ik_converged_ticks", converged},
                             {"ticks", o.steps_per_point}});
    if (!o.json)
      std::cerr << "point " << point_index << "/" << points.size() << ": gaze error " << err
                << " rad at " << dist << " m (commanded pose: " << commanded_err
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
                       {"video", video_path.string()},
                       {"sheet", sheet_path.string()}};
  if (o.json) {
    print_json(report);
  } else {
    std::cout << "wrote " << sheet_path.string() << " and " << video_path.string() << "\n";
  }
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
