// The 2-arm version of a 3-arm episode, as the paper makes it for the non-AV camera
// configurations: the recorded states (all_qpos without the AV arm's 7 joints) placed in the
// 2-arm scene and rendered with its four cameras; qpos, qvel and action keep their first 14
// columns (the two manipulators).
#include "app/rerender.hpp"

#include <mujoco/mujoco.h>

#include "host/episode_reader.hpp"
#include "host/episode_recorder.hpp"
#include "sim/renderer.hpp"
#include "sim/world.hpp"

namespace avaloha::app {

namespace {
// In the 3-arm model's qpos: left arm 6 + 2 fingers, right arm 6 + 2 fingers, then the AV arm.
constexpr int kAvFirst = 16, kAvCount = 7, kTwoArmJoints = 14;
}  // namespace

void rerender_two_arm(const std::string& in, const std::string& out, int width, int height,
                      const std::vector<std::string>& joint_names) {
  const host::EpisodeReader ep(in);
  std::int64_t rows = 0, vrows = 0;
  int nq = 0, nv_cols = 0;
  const std::vector<double> all = ep.matrix("observations/all_qpos", rows, nq);
  const std::vector<double> qvel = ep.matrix("observations/qvel", vrows, nv_cols);
  const std::string task = ep.text_attribute("task");
  sim::WorldOptions wo;
  wo.av_arm = false;
  sim::World world(task, wo);
  if (world.qpos_count() != nq - kAvCount || ep.joints() < kTwoArmJoints || vrows != rows)
    throw std::runtime_error(in + ": its all_qpos has " + std::to_string(nq) +
                             " values; the 2-arm " + task + " scene takes " +
                             std::to_string(world.qpos_count() + kAvCount) +
                             " (is it a 3-arm episode?)");
  sim::Renderer renderer(world.model(), width, height);
  std::vector<int> ids;
  std::vector<std::vector<std::uint8_t>> rgb;
  host::EpisodeInfo info;
  info.path = out;
  info.task = task;
  info.seed = static_cast<std::uint64_t>(ep.number_attribute("seed", 0));
  info.fps = ep.number_attribute("fps", 25);
  info.backend = "sim (2-arm re-render of " + in + ")";
  info.joint_names.assign(joint_names.begin(), joint_names.begin() + kTwoArmJoints);
  for (const auto& c : world.camera_names()) {
    ids.push_back(mj_name2id(world.model(), mjOBJ_CAMERA, c.c_str()));
    rgb.emplace_back(static_cast<std::size_t>(width) * height * 3);
    info.cameras.push_back({c, width, height});
  }
  host::EpisodeRecorder recorder(info);
  std::vector<double> q2(static_cast<std::size_t>(world.qpos_count()));
  std::vector<hal::FrameView> frames(ids.size());
  const int cols = ep.joints();
  for (std::int64_t t = 0; t < rows; ++t) {
    const double* row = all.data() + t * nq;
    std::size_t k = 0;
    for (int i = 0; i < nq; ++i)
      if (i < kAvFirst || i >= kAvFirst + kAvCount) q2[k++] = row[i];
    if (!world.set_qpos(q2))
      throw std::runtime_error(in + ": tick " + std::to_string(t) + " has a non-finite state");
    for (std::size_t c = 0; c < ids.size(); ++c) {
      renderer.render(world.data(), ids[c], rgb[c]);
      frames[c] = {rgb[c].data(), width, height, 0, static_cast<std::uint64_t>(t + 1)};
    }
    host::TickRecord r;
    r.tick = t;
    r.now_ns = static_cast<std::int64_t>(static_cast<double>(t) / info.fps * 1e9);
    r.joints = kTwoArmJoints;
    for (int j = 0; j < kTwoArmJoints; ++j) {
      r.position[j] = ep.qpos()[t * cols + j];
      r.velocity[j] = qvel[t * nv_cols + j];
      r.command[j] = ep.action()[t * cols + j];
    }
    r.frames = frames;
    recorder.on_tick(r);
  }
  recorder.set_attribute("stage", static_cast<std::int64_t>(ep.number_attribute("stage", -1)));
  recorder.set_attribute("success", static_cast<std::int64_t>(ep.number_attribute("success", 0)));
  recorder.set_attribute("source", in);
  if (!recorder.finish()) throw std::runtime_error(recorder.error());
}

}  // namespace avaloha::app
