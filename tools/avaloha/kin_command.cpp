// `avaloha kin`: forward kinematics and IK of one arm for bring-up and scripts: `fk` prints the
// world pose of the arm's frames for a joint vector, `ik` solves for a pose or a look-at point,
// `chains` lists joints, limits and frames of the built-in chains.
#include <cmath>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

#include "common.hpp"
#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "host/kin/query.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::cli {
namespace {

using json = nlohmann::json;
using namespace avaloha::kin;

Eigen::Vector3d parse_vec3(const std::string& flag, const std::string& text) {
  const auto v = parse_numbers(flag, text);
  if (v.size() != 3)
    throw UsageError(flag + " takes 3 values x,y,z; got " + std::to_string(v.size()));
  return {v[0], v[1], v[2]};
}

JointVector parse_q(const Chain& c, const std::string& flag, const std::string& text,
                    bool degrees) {
  return joint_vector(c, parse_numbers(flag, text), degrees, flag);
}

JointVector rest_pose(const Chain& c) {
  return home_pose(*parse_arm(c.name()));
}

json pose_json(const Pose& p) {
  const Eigen::Quaterniond q = quaternion(p);
  json rot = json::array();
  for (int r = 0; r < 3; ++r)
    rot.push_back({p.rot(r, 0), p.rot(r, 1), p.rot(r, 2)});
  return {{"pos", {p.pos.x(), p.pos.y(), p.pos.z()}},
          {"quat", {q.w(), q.x(), q.y(), q.z()}},
          {"rot", rot}};
}

std::string fixed(double v, int w = 9, int prec = 5) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(prec) << std::setw(w) << v;
  return s.str();
}

void print_pose_row(const std::string& name, const Pose& p, std::size_t width) {
  const Eigen::Quaterniond q = quaternion(p);
  std::cout << std::left << std::setw(static_cast<int>(width)) << name << std::right
            << fixed(p.pos.x()) << fixed(p.pos.y()) << fixed(p.pos.z()) << fixed(q.w(), 10)
            << fixed(q.x()) << fixed(q.y()) << fixed(q.z()) << "\n";
}

Chain chain_for(const std::string& arm) {
  const auto id = parse_arm(arm);
  if (!id) throw UsageError("--arm " + arm + ": use " + protocol::simulated_arm_names());
  return Chain::builtin(*id);
}

struct FkOptions {
  std::string arm = std::string(protocol::active_vision_arm().name), q;
  bool degrees = false, json = false;
};

int run_fk(const FkOptions& o) {
  const Chain c = chain_for(o.arm);
  const JointVector q = o.q.empty() ? rest_pose(c) : parse_q(c, "--q", o.q, o.degrees);
  if (o.json) {
    json frames = json::array();
    for (int f = 0; f < c.frame_count(); ++f) {
      json fr = pose_json(c.fk(q, f));
      fr["name"] = std::string(c.frame_name(f));
      fr["kind"] = c.frame_kind(f) == FrameKind::kCamera ? "camera" : "site";
      fr["ik_frame"] = f == c.ee_frame();
      frames.push_back(fr);
    }
    print_json({{"arm", std::string(c.name())},
                {"joints", joint_names(c)},
                {"q", std::vector<double>(q.data(), q.data() + q.size())},
                {"base", pose_json(c.base())},
                {"frames", frames},
                {"chains_from", std::string(builtin_chain_origin())}});
    return 0;
  }
  std::cout << "arm " << c.name() << ", q [rad] =";
  for (int j = 0; j < c.dof(); ++j)
    std::cout << " " << c.joint_name(j) << "=" << q[j];
  std::cout << "\nworld frame (table centre, z up); cameras look along -z\n";
  std::size_t width = 6;
  for (int f = 0; f < c.frame_count(); ++f)
    width = std::max(width, c.frame_name(f).size() + 3);
  std::cout << std::left << std::setw(static_cast<int>(width)) << "frame" << std::right
            << std::setw(9) << "x" << std::setw(9) << "y" << std::setw(9) << "z" << std::setw(10)
            << "qw" << std::setw(9) << "qx" << std::setw(9) << "qy" << std::setw(9) << "qz"
            << "\n";
  print_pose_row("base", c.base(), width);
  for (int f = 0; f < c.frame_count(); ++f)
    print_pose_row(std::string(c.frame_name(f)) + (f == c.ee_frame() ? " *" : ""), c.fk(q, f),
                   width);
  std::cout << "(* = the frame the IK drives)\n";
  return 0;
}

struct IkOptions {
  std::string arm = std::string(protocol::active_vision_arm().name), pos, quat, rpy, look_at, start,
              frame, solver = "auto";
  double distance = 0.35;
  int ticks = 100, restarts = 20;
  std::uint64_t rng_seed = 1;
  bool degrees = false, json = false;
};

IkQuery ik_query(const Chain& c, const IkOptions& o) {
  IkQuery q;
  q.frame = o.frame;
  if (!o.start.empty()) q.start = parse_q(c, "--start", o.start, o.degrees);
  if (!o.pos.empty()) q.position = parse_vec3("--pos", o.pos);
  if (!o.quat.empty() && !o.rpy.empty()) throw UsageError("--quat and --rpy both given; use one");
  if (!o.quat.empty()) {
    const auto v = parse_numbers("--quat", o.quat);
    if (v.size() != 4) throw UsageError("--quat takes 4 values w,x,y,z");
    q.rotation = rotation_from_quaternion(v[0], v[1], v[2], v[3]);
  } else if (!o.rpy.empty()) {
    q.rotation = rotation_from_rpy(parse_vec3("--rpy", o.rpy) * (o.degrees ? M_PI / 180.0 : 1.0));
  }
  if (!o.look_at.empty()) q.look_at = parse_vec3("--look-at", o.look_at);
  q.distance = o.distance;
  q.solver = o.solver;
  q.ticks = o.ticks;
  q.restarts = o.restarts;
  q.rng_seed = o.rng_seed;
  return q;
}

int run_ik(const IkOptions& o) {
  const Chain c = chain_for(o.arm);
  const IkAnswer a = solve_query(c, ik_query(c, o));
  const auto& [frame, solver, target, got, start, q, st, limited] = a;
  if (o.json) {
    print_json({{"arm", std::string(c.name())},
                {"frame", std::string(c.frame_name(frame))},
                {"solver", solver},
                {"target", pose_json(target)},
                {"start", std::vector<double>(start.data(), start.data() + start.size())},
                {"q", std::vector<double>(q.data(), q.data() + q.size())},
                {"reached", pose_json(got)},
                {"status",
                 {{"outcome", ik_outcome_name(st.outcome)},
                  {"converged", st.converged()},
                  {"iterations", st.iterations},
                  {"pos_residual_m", st.pos_residual},
                  {"rot_residual_rad", st.rot_residual},
                  {"limit_hits", st.limit_hits},
                  {"limited_joints", limited},
                  {"velocity_clipped", st.velocity_clipped},
                  {"target_clamped", st.target_clamped},
                  {"singular", st.singular},
                  {"min_singular_value", st.min_singular_value}}}});
  } else {
    std::cout << "arm " << c.name() << ", frame " << c.frame_name(frame) << ", solver " << solver
              << "\n";
    std::cout << "target  pos " << target.pos.transpose() << "\n";
    std::cout << "q [rad]";
    for (int j = 0; j < c.dof(); ++j)
      std::cout << " " << c.joint_name(j) << "=" << fixed(q[j], 0, 6);
    std::cout << "\nstatus  " << ik_outcome_name(st.outcome) << " after " << st.iterations
              << " iterations; residual " << fixed(st.pos_residual * 1000, 0, 3) << " mm, "
              << fixed(st.rot_residual, 0, 5) << " rad";
    if (!limited.empty()) {
      std::cout << (st.converged() ? "; touched limits on the way:" : "; held by limits:");
      for (const auto& n : limited)
        std::cout << " " << n;
    }
    if (st.singular) std::cout << "; near a singularity";
    std::cout << "\n";
    if (!st.converged())
      std::cout << "not reached: the target may be out of reach or blocked by joint limits; the "
                   "joints above "
                   "are the closest found\n";
  }
  return st.converged() ? 0 : 1;
}

int run_chains(bool as_json) {
  json arms = json::array();
  for (ArmId a : {ArmId::kLeft, ArmId::kRight, ArmId::kMiddle}) {
    const Chain c = Chain::builtin(a);
    json joints = json::array(), frames = json::array();
    for (int j = 0; j < c.dof(); ++j)
      joints.push_back({{"name", std::string(c.joint_name(j))},
                        {"lower", c.lower()[j]},
                        {"upper", c.upper()[j]}});
    for (int f = 0; f < c.frame_count(); ++f)
      frames.push_back(std::string(c.frame_name(f)));
    arms.push_back({{"arm", std::string(c.name())},
                    {"joints", joints},
                    {"frames", frames},
                    {"ik_frame", std::string(c.frame_name(c.ee_frame()))}});
    if (!as_json) {
      std::cout << c.name() << ": " << c.dof() << " joints, IK frame " << c.frame_name(c.ee_frame())
                << "\n";
      for (int j = 0; j < c.dof(); ++j)
        std::cout << "  " << std::left << std::setw(22) << c.joint_name(j) << std::right
                  << fixed(c.lower()[j]) << " .. " << fixed(c.upper()[j]) << " rad\n";
      std::cout << "  frames:";
      for (int f = 0; f < c.frame_count(); ++f)
        std::cout << " " << c.frame_name(f);
      std::cout << "\n";
    }
  }
  if (as_json)
    print_json({{"chains_from", std::string(builtin_chain_origin())}, {"arms", arms}});
  else
    std::cout << "chains generated from " << builtin_chain_origin() << "\n";
  return 0;
}

template <class F>
void guarded(CLI::App* cmd, const char* name, F f) {
  cmd->callback([name, f] {
    int rc = 0;
    try {
      rc = f();
    } catch (const std::exception& e) {  // UsageError, or the library's invalid_argument
      std::cerr << "avaloha kin " << name << ": " << e.what() << "\n";
      rc = 2;
    }
    throw CLI::RuntimeError(rc);
  });
}

}  // namespace

void register_kin(CLI::App& app) {
  auto* kin = app.add_subcommand("kin", "forward kinematics and IK of one arm (bring-up, scripts)");
  kin->require_subcommand(1);
  std::vector<std::string> arms;
  for (const auto& a : protocol::simulated_arms())
    arms.emplace_back(a.name);

  auto fo = std::make_shared<FkOptions>();
  auto* fk = kin->add_subcommand("fk", "world pose of the arm's frames for a joint vector");
  fk->add_option("--arm", fo->arm, "arm")->check(CLI::IsMember(arms))->capture_default_str();
  fk->add_option("--q", fo->q,
                 "joint values, comma separated, in the arm's joint order (default: rest pose)");
  fk->add_flag("--deg", fo->degrees, "joint values in degrees");
  fk->add_flag("--json", fo->json, "JSON output");
  guarded(fk, "fk", [fo] { return run_fk(*fo); });

  auto io = std::make_shared<IkOptions>();
  auto* ik = kin->add_subcommand(
      "ik",
      "joints for a target pose or a look-at point (exit 0 reached, 1 not reached, 2 bad input)");
  ik->add_option("--arm", io->arm, "arm")->check(CLI::IsMember(arms))->capture_default_str();
  ik->add_option("--pos", io->pos, "target position x,y,z [m], world frame");
  ik->add_option("--quat", io->quat, "target orientation w,x,y,z (default: the start pose's)");
  ik->add_option("--rpy", io->rpy, "target orientation roll,pitch,yaw (R = Rz Ry Rx)");
  ik->add_option("--look-at", io->look_at, "point x,y,z for the frame to watch (gaze mode)");
  ik->add_option("--distance", io->distance, "viewing distance for --look-at [m]")
      ->capture_default_str();
  ik->add_option("--start", io->start, "start joints (default: rest pose)");
  ik->add_option("--frame", io->frame, "frame to place (default: the arm's IK frame)");
  ik->add_option("--solver", io->solver,
                 "auto = the arm's teleop IK (middle: dls, left/right: grad)")
      ->check(CLI::IsMember({"auto", "dls", "grad"}))
      ->capture_default_str();
  ik->add_option("--ticks", io->ticks, "control ticks per attempt")->capture_default_str();
  ik->add_option("--restarts", io->restarts, "seeded restarts when an attempt fails")
      ->capture_default_str();
  ik->add_option("--rng-seed", io->rng_seed, "seed of the restart generator")
      ->capture_default_str();
  ik->add_flag("--deg", io->degrees, "--start and --rpy in degrees");
  ik->add_flag("--json", io->json, "JSON output");
  guarded(ik, "ik", [io] { return run_ik(*io); });

  auto js = std::make_shared<bool>(false);
  auto* ch = kin->add_subcommand("chains", "joints, limits and frames of the built-in chains");
  ch->add_flag("--json", *js, "JSON output");
  guarded(ch, "chains", [js] { return run_chains(*js); });
}

}  // namespace avaloha::cli
