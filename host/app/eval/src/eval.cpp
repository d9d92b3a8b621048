#include "app/eval.hpp"

#include <algorithm>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/episode_media.hpp"
#include "app/run_config.hpp"
#include "app/session.hpp"
#include "host/act/policy_controller.hpp"
#include "host/episode_reader.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

EvalRollout run_eval_rollout(const act::ActPolicy& policy, const EvalRolloutRequest& q) {
  const sim::TaskInfo* task = sim::find_task(q.task);
  if (task == nullptr)
    throw ConfigError("--task " + q.task + ": use " + std::string(sim::task_names()));
  const auto& c = policy.config();
  RunConfig rc;
  rc.backend = BackendKind::kSim;
  rc.task = q.task;
  rc.seed = q.seed;
  rc.two_arm = c.state_dim == 14;  // a 14-joint policy runs in the 2-arm scene (non-AV)
  rc.cameras.render = true;
  rc.cameras.width = c.image_width;
  rc.cameras.height = c.image_height;
  rc.controller.type = ControllerType::kAct;
  rc.controller.checkpoint = q.checkpoint;
  rc.ticks = q.ticks > 0 ? q.ticks : task->episode_length;
  rc.out.clear();
  if (!q.episode_path.empty()) fs::remove(q.episode_path);
  rc.record.episode = q.episode_path;
  // The loaded policy, shared by every rollout of this process.
  act::PolicyController* controller = nullptr;
  Session session(rc, "eval seed " + std::to_string(q.seed), nullptr,
                  [&](const ControllerContext& ctx, std::vector<std::shared_ptr<void>>&) {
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
  const RunReport rep = session.run();
  EvalRollout r;
  r.seed = q.seed;
  for (int st : rep.stages)
    r.best_stage = std::max(r.best_stage, st);
  r.final_stage = rep.stage;
  r.ticks = rep.ticks;
  r.stop = host::stop_reason_name(rep.stop);
  const auto& k = controller->counters();
  r.inferences = k.inferences;
  r.late_chunks = k.late_chunks;
  r.inference_ms_mean = k.inferences ? k.total_inference_ns / 1e6 / k.inferences : 0.0;
  r.inference_ms_max = k.max_inference_ns / 1e6;
  r.why = controller->why();
  if (!rep.episode_path.empty()) {
    r.episode = rep.episode_path;
    const auto video = fs::path(rep.episode_path).replace_extension(".mp4").string();
    if (write_camera_video(host::EpisodeReader(rep.episode_path), video)) r.video = video;
  }
  return r;
}

bool plot_stage_table(const StageTable& t, const std::string& path) {
  const int groups = static_cast<int>(t.stages.size());
  const int w = 160 + 110 * groups, h = 360, base = h - 60, top = 40;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar colours[] = {{180, 110, 30}, {40, 140, 240}, {60, 170, 60}, {160, 60, 160}};
  cv::putText(img, "avaloha eval: " + t.task + ", % of episodes reaching each stage", {10, 22},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  for (int g = 0; g <= 100; g += 25) {
    const int y = base - (base - top) * g / 100;
    cv::line(img, {60, y}, {w - 10, y}, cv::Scalar(225, 225, 225), 1);
    cv::putText(img, std::to_string(g), {25, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
  }
  const int bar = std::max(6, 80 / std::max<int>(1, static_cast<int>(t.percent.size())));
  for (int s = 0; s < groups; ++s) {
    const int x0 = 80 + 110 * s;
    for (std::size_t k = 0; k < t.percent.size(); ++k) {
      const int y = base - static_cast<int>((base - top) * t.percent[k][s] / 100.0);
      cv::rectangle(img, {x0 + static_cast<int>(k) * bar, y},
                    {x0 + static_cast<int>(k + 1) * bar - 2, base}, colours[k % 4], cv::FILLED);
    }
    cv::putText(img, t.stages[s], {x0, base + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  for (std::size_t k = 0; k < t.labels.size() && k < 4; ++k)
    cv::putText(img, t.labels[k], {80 + 150 * static_cast<int>(k), h - 14},
                cv::FONT_HERSHEY_SIMPLEX, 0.38, colours[k % 4], 1, cv::LINE_AA);
  try {
    return cv::imwrite(path, img);
  } catch (const cv::Exception&) {
    return false;
  }
}

}  // namespace avaloha::app
