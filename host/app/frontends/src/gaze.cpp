// Gaze errors from the recorded joints, through the AV arm's chain (the same FK as MuJoCo's to
// 1e-9, test_kin_vs_mujoco).
#include "app/gaze.hpp"

#include <algorithm>
#include <cmath>

#include "app/run_config.hpp"
#include "host/kin/chain.hpp"

namespace avaloha::app {

std::vector<GazePoint> gaze_errors(const host::EpisodeReader& ep,
                                   const std::vector<std::array<double, 3>>& points,
                                   int ticks_per_point) {
  if (ep.joints() != 21) throw ConfigError("gaze: the episode has no AV arm (3-arm, 21 joints)");
  const kin::Chain chain = kin::Chain::builtin(kin::ArmId::kMiddle);
  auto error_at = [&](const std::vector<double>& rows, std::int64_t t,
                      const std::array<double, 3>& p, double& dist) {
    kin::JointVector q(7);
    for (int j = 0; j < 7; ++j)
      q[j] = rows[static_cast<std::size_t>(t * 21 + 14 + j)];
    const kin::Pose cam = chain.fk(q, chain.ee_frame());
    const Eigen::Vector3d to = Eigen::Vector3d(p[0], p[1], p[2]) - cam.pos;
    dist = to.norm();
    return std::acos(std::clamp(cam.rot.col(0).dot(to) / dist, -1.0, 1.0));
  };
  std::vector<GazePoint> out;
  for (std::size_t i = 0; i < points.size(); ++i) {
    GazePoint g;
    g.point = points[i];
    const std::int64_t first = static_cast<std::int64_t>(i) * ticks_per_point;
    const std::int64_t last = std::min<std::int64_t>(first + ticks_per_point, ep.ticks()) - 1;
    for (std::int64_t t = first; t <= last; ++t) {
      double dist = 0;
      const double err = error_at(ep.qpos(), t, g.point, dist);
      if (err < 0.02 && g.settled_after_ticks < 0)
        g.settled_after_ticks = static_cast<int>(t - first + 1);
      if (err >= 0.02) g.settled_after_ticks = -1;
      g.final_error_rad = err;
      g.final_distance_m = dist;
      double unused = 0;
      g.commanded_error_rad = error_at(ep.action(), t, g.point, unused);
      ++g.ticks;
    }
    out.push_back(g);
  }
  return out;
}

}  // namespace avaloha::app
