#include "host/kin/query.hpp"

#include <random>
#include <sstream>
#include <stdexcept>

namespace avaloha::kin {

std::string joint_names(const Chain& c) {
  std::string s;
  for (int j = 0; j < c.dof(); ++j)
    s += (j ? "," : "") + std::string(c.joint_name(j));
  return s;
}

JointVector joint_vector(const Chain& c, const std::vector<double>& v, bool degrees,
                         const std::string& what) {
  if (static_cast<int>(v.size()) != c.dof())
    throw std::invalid_argument(what + ": arm " + std::string(c.name()) + " has " +
                                std::to_string(c.dof()) + " joints (" + joint_names(c) + "); got " +
                                std::to_string(v.size()) + " values");
  JointVector q(c.dof());
  for (int j = 0; j < c.dof(); ++j) {
    q[j] = degrees ? v[static_cast<std::size_t>(j)] * M_PI / 180.0 : v[static_cast<std::size_t>(j)];
    if (q[j] < c.lower()[j] - 1e-9 || q[j] > c.upper()[j] + 1e-9) {
      std::ostringstream m;
      m << what << ": " << c.joint_name(j) << " = " << q[j] << " rad is outside its range ["
        << c.lower()[j] << ", " << c.upper()[j] << "] rad";
      throw std::invalid_argument(m.str());
    }
  }
  return q;
}

Eigen::Matrix3d rotation_from_rpy(const Eigen::Vector3d& r) {
  return (Eigen::AngleAxisd(r.z(), Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(r.y(), Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(r.x(), Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Matrix3d rotation_from_quaternion(double w, double x, double y, double z) {
  const Eigen::Quaterniond q(w, x, y, z);
  if (!(q.norm() > 1e-9)) throw std::invalid_argument("--quat has zero length");
  return q.normalized().toRotationMatrix();
}

IkAnswer solve_query(const Chain& c, const IkQuery& query) {
  IkAnswer a;
  a.frame = c.ee_frame();
  if (!query.frame.empty()) {
    a.frame = c.frame_index(query.frame);
    if (a.frame < 0) {
      std::string names;
      for (int f = 0; f < c.frame_count(); ++f)
        names += (f ? ", " : "") + std::string(c.frame_name(f));
      throw std::invalid_argument("--frame " + query.frame + ": arm " + std::string(c.name()) +
                                  " has " + names);
    }
  }
  a.start = query.start ? *query.start : home_pose(*parse_arm(c.name()));
  const Pose now = c.fk(a.start, a.frame);
  a.target = now;
  if (query.look_at) {
    if (query.position || query.rotation)
      throw std::invalid_argument("--look-at replaces --pos/--quat/--rpy; give one or the other");
    const auto goal = look_at(now, *query.look_at, query.distance);
    if (!goal) throw std::invalid_argument("--distance must be a finite number > 0");
    a.target = *goal;
  } else {
    if (!query.position)
      throw std::invalid_argument(
          "give a target: --pos x,y,z [--quat w,x,y,z | --rpy r,p,y] or --look-at x,y,z");
    a.target.pos = *query.position;
    if (query.rotation) a.target.rot = *query.rotation;
  }
  a.solver = query.solver == "auto" ? (c.dof() == 7 ? "dls" : "grad") : query.solver;
  if (a.solver != "dls" && a.solver != "grad")
    throw std::invalid_argument("--solver " + query.solver + ": use auto, dls or grad");
  if (a.solver == "grad" && c.dof() != 6)
    throw std::invalid_argument("--solver grad is the manipulators' IK; the AV arm uses dls");
  if (query.ticks < 1 || query.restarts < 0)
    throw std::invalid_argument("--ticks must be >= 1 and --restarts >= 0");
  std::mt19937_64 rng(query.rng_seed);
  a.q = JointVector(c.dof());
  if (a.solver == "dls") {
    DlsParams p;
    if (c.dof() == 6) p.k_null.fill(0);
    a.status = solve_restarts(DlsIk(c, p, a.frame), a.target, a.start, a.q, query.ticks,
                              query.restarts, rng);
  } else {
    a.status = solve_restarts(GradIk(c, GradParams{}, a.frame), a.target, a.start, a.q, query.ticks,
                              query.restarts, rng);
  }
  a.reached = c.fk(a.q, a.frame);
  for (int j = 0; j < c.dof(); ++j)
    if (a.status.limit_mask & (1u << j)) a.limited_joints.emplace_back(c.joint_name(j));
  return a;
}

}  // namespace avaloha::kin
