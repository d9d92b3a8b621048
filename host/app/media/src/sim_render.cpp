// `avaloha sim render` as a replay session: the start's frames as stills and a contact sheet,
// the steps (the start pose held, or given actions) through host::Loop and its guard as a video.
#include "app/sim_render.hpp"

#include <algorithm>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "app/episode_media.hpp"
#include "app/session.hpp"
#include "host/controllers.hpp"
#include "protocol/robot_description.hpp"
#include "sim/robot.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;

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

namespace {

// Films the session: tick 0's frames are the stills; the frames of tick k >= 1 (the world after
// k steps) are the video's k-th frame. An offline tool's sink: it encodes on the tick thread.
class Filmer final : public SessionHooks {
 public:
  Filmer(const SimRenderRequest& q, int steps) : q_(q), steps_(steps) {}
  void wrap(Backend& b) override {
    world_ = &b.sim->world();
    for (hal::Camera* c : b.cameras)
      names_.emplace_back(c->name());
  }
  host::TickSink* sink() override { return &sink_; }
  void report(const host::Loop&, const std::string&, nlohmann::json&) override {}

  std::vector<cv::Mat> stills;
  cv::VideoWriter video;
  std::string error;
  int max_stage = 0;

 private:
  struct Sink final : host::TickSink {
    Filmer* f;
    explicit Sink(Filmer* owner) : f(owner) {}
    void on_tick(const host::TickRecord& r) noexcept override { f->on_tick(r); }
  };
  void on_tick(const host::TickRecord& r) noexcept {
    try {
      std::vector<cv::Mat> frames;
      for (const hal::FrameView& v : r.frames) {
        cv::Mat bgr;
        cv::cvtColor(cv::Mat(v.height, v.width, CV_8UC3, const_cast<std::uint8_t*>(v.rgb)), bgr,
                     cv::COLOR_RGB2BGR);
        frames.push_back(bgr);
      }
      if (r.tick == 0) {
        stills = frames;
        return;
      }
      max_stage = std::max(max_stage, world_->stage());
      if (video.isOpened())
        video.write(contact_sheet(frames, names_, 2,
                                  q_.task + "  step " + std::to_string(r.tick) + "/" +
                                      std::to_string(steps_) + "  stage " +
                                      std::to_string(world_->stage())));
      if (q_.progress && r.tick % 25 == 0) q_.progress(static_cast<int>(r.tick), steps_);
    } catch (const std::exception& e) {
      if (error.empty()) error = e.what();
    }
  }
  const SimRenderRequest& q_;
  int steps_;
  const sim::World* world_ = nullptr;
  std::vector<std::string> names_;
  Sink sink_{this};
};

}  // namespace

SimRenderResult render_sim(const SimRenderRequest& q) {
  RunConfig c;
  c.backend = BackendKind::kSim;
  c.task = q.task;
  c.seed = q.seed;
  c.two_arm = q.two_arm;
  c.model_dir = q.model_dir;
  c.cameras.render = true;
  c.cameras.width = q.width;
  c.cameras.height = q.height;
  c.cameras.gl = q.gl;
  c.out.clear();
  std::vector<std::vector<double>> actions;
  if (!q.actions.empty()) actions = read_number_rows(q.actions);
  const int steps = q.actions.empty() ? q.steps : static_cast<int>(actions.size());
  // One tick for the stills, then one a step. The replay holds the start pose (arms home,
  // grippers open) unless actions are given; its last row is held for the last step's frame.
  c.ticks = steps + 1;
  // The replay is made below, from the world's start (a front end's controller: the type's own
  // rules, hold's, are the default ones).
  c.controller.type = ControllerType::kHold;
  Filmer film(q, steps);
  Session session(c, "sim render", &film, [&](const ControllerContext& ctx, auto&) {
    const sim::World& w = ctx.backend.sim->world();
    std::vector<double> hold(w.joint_count());
    w.joint_positions(hold);
    for (const auto& arm : protocol::simulated_arms())
      if (arm.has_gripper &&
          arm.first_control + arm.joint_index("gripper") < static_cast<int>(hold.size()))
        hold[static_cast<std::size_t>(arm.first_control + arm.joint_index("gripper"))] = 1.0;
    // Read again with the scene's width: a row of another length is named by its line.
    if (!q.actions.empty()) actions = read_number_rows(q.actions, hold.size());
    std::vector<std::vector<double>> rows = actions.empty() ? std::vector(1, hold) : actions;
    rows.resize(static_cast<std::size_t>(steps) + 1, rows.back());
    return std::make_unique<host::ReplayController>(std::move(rows));
  });
  fs::create_directories(q.out);
  SimRenderResult out;
  out.gl = sim::gl_backend_name(session.backend().sim->gl_backend());
  if (steps > 0) {
    out.video = (fs::path(q.out) / "episode.mp4").string();
    film.video = open_mp4(out.video, 1.0 / session.backend().period_s,
                          cv::Size(2 * q.width, 28 + 3 * q.height));
    if (!film.video.isOpened()) throw ConfigError("cannot open " + out.video + " for writing");
  }
  const RunReport r = session.run();
  if (!r.ok) throw ConfigError("the render run stopped: " + r.why);
  if (!film.error.empty()) throw ConfigError("filming the run: " + film.error);
  film.video.release();
  for (hal::Camera* cam : session.backend().cameras)
    out.cameras.emplace_back(cam->name());
  for (std::size_t i = 0; i < out.cameras.size() && i < film.stills.size(); ++i) {
    const auto path = fs::path(q.out) / (out.cameras[i] + "." + q.format);
    cv::imwrite(path.string(), film.stills[i]);
    out.files.push_back(path.string());
  }
  const std::string title = q.task + "  seed " + std::to_string(q.seed) + "  " +
                            (q.two_arm ? "2-arm scene" : "AV-ALOHA") + "  (" + out.gl + ")";
  out.contact_sheet = (fs::path(q.out) / ("contact_sheet." + q.format)).string();
  cv::imwrite(out.contact_sheet, contact_sheet(film.stills, out.cameras, 2, title));
  out.steps = steps;
  out.max_stage = film.max_stage;
  return out;
}

}  // namespace avaloha::app
