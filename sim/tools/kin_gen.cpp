// avaloha-kin-gen: writes the arms' kinematic chains, read off the simulation's own MuJoCo model,
// as a C++ source of plain data for host/kin (so the solvers never call MuJoCo).
#include <mujoco/mujoco.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "protocol/robot_description.hpp"

#include "sim/world.hpp"

namespace {

struct FrameWant {
  std::string name;
  bool camera;
};
struct ArmWant {
  std::string arm;
  std::vector<std::string> joints;
  std::vector<FrameWant>
      frames;             // each moved by every joint of the arm; first = the IK end effector
  std::string base_site;  // fixed: Chain::base(), not a frame
};

// The chains of the robot description's simulated arms, by the model's names: a follower's six
// revolute joints (not the gripper), its gripper sites and wrist camera; the AV arm's seven joints,
// the ZED's centre and eye sites and its eye cameras.
std::vector<ArmWant> wanted() {
  namespace pr = avaloha::protocol;
  std::vector<ArmWant> arms;
  for (const auto& d : pr::simulated_arms()) {
    ArmWant a;
    a.arm = d.name;
    const std::string arm(d.name);
    for (int j = 0; j < pr::kDescribedJoints; ++j)
      if (d.joints[static_cast<std::size_t>(j)] != "gripper")
        a.joints.emplace_back(d.model_joints[static_cast<std::size_t>(j)]);
    if (d.role == pr::ArmRole::kActiveVision) {
      a.frames.push_back({arm + "_zed_camera_center", false});
      for (const auto& c : pr::cameras())
        if (c.arm == d.name)
          a.frames.push_back({arm + "_" + std::string(c.name) + "_frame", false});
    } else {
      a.frames = {{arm + "_gripper_control", false}, {arm + "_gripper", false}};
    }
    for (const auto& c : pr::cameras())
      if (c.arm == d.name) a.frames.push_back({std::string(c.name), true});
    a.base_site = arm + "_base";
    arms.push_back(a);
  }
  return arms;
}

[[noreturn]] void die(const std::string& what) {
  std::cerr << "avaloha-kin-gen: " << what << "\n";
  std::exit(1);
}

std::string num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string arr(const double* v, int n) {
  std::string s = "{";
  for (int i = 0; i < n; ++i)
    s += (i ? ", " : "") + num(v[i]);
  return s + "}";
}

std::uint64_t fnv1a(const std::string& text, std::uint64_t h = 1469598103934665603ull) {
  for (unsigned char c : text)
    h = (h ^ c) * 1099511628211ull;
  return h;
}

int id_of(const mjModel* m, mjtObj type, const std::string& name) {
  const int id = mj_name2id(m, type, name.c_str());
  if (id < 0)
    die("the model has no " + name + "; the chain list in sim/tools/kin_gen.cpp is stale");
  return id;
}

// The frame must move with exactly the arm's joints, in order, and no others (fingers, objects).
void check_ancestry(const mjModel* m, int body, const ArmWant& arm, const std::string& frame) {
  std::vector<int> joints;
  for (int b = body; b > 0; b = m->body_parentid[b])
    for (int j = m->body_jntadr[b] + m->body_jntnum[b] - 1; j >= m->body_jntadr[b]; --j)
      joints.insert(joints.begin(), j);
  if (joints.size() != arm.joints.size())
    die(frame + " does not move with exactly the arm's joints");
  for (std::size_t i = 0; i < joints.size(); ++i)
    if (joints[i] != id_of(m, mjOBJ_JOINT, arm.joints[i]))
      die(frame + ": joint " + std::to_string(i) + " is not " + arm.joints[i]);
}

}  // namespace

int main(int argc, char** argv) {
  std::string out, model_dir;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--out" && i + 1 < argc)
      out = argv[++i];
    else if (a == "--model-dir" && i + 1 < argc)
      model_dir = argv[++i];
    else if (a == "--help" || a == "-h") {
      std::cout << "usage: avaloha-kin-gen --out FILE.cpp [--model-dir sim/models]\n"
                   "Reads the 3-arm AV-ALOHA model and writes its arm chains as C++ data.\n";
      return 0;
    } else
      die("unknown argument '" + a + "' (see --help)");
  }
  if (out.empty()) die("--out FILE.cpp is required");
  if (model_dir.empty()) model_dir = avaloha::sim::default_model_dir();

  avaloha::sim::install_mujoco_handlers();
  // The arms are the same in every task scene; peg_insertion is only the carrier.
  std::unique_ptr<avaloha::sim::World> world;
  try {
    avaloha::sim::WorldOptions opt;
    opt.model_dir = model_dir;
    world = std::make_unique<avaloha::sim::World>("peg_insertion", opt);
  } catch (const std::exception& e) {
    die(e.what());
  }
  const mjModel* m = world->model();
  mjData* d = mj_makeData(m);
  mj_resetData(m, d);
  for (int j = 0; j < m->njnt; ++j)
    if (m->jnt_type[j] == mjJNT_HINGE || m->jnt_type[j] == mjJNT_SLIDE)
      d->qpos[m->jnt_qposadr[j]] = 0;
  mj_kinematics(m, d);
  mj_camlight(m, d);  // camera poses are not part of mj_kinematics

  std::uint64_t hash = 1469598103934665603ull;
  for (const char* f : {"scene.xml", "arm.xml", "av_arm.xml"}) {
    std::ifstream in(model_dir + "/" + f, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    hash = fnv1a(s.str(), hash);
  }
  char origin[128];
  std::snprintf(origin, sizeof origin, "sim/models scene.xml+arm.xml+av_arm.xml fnv1a64 %016llx",
                static_cast<unsigned long long>(hash));

  std::ostringstream src;
  src << "// Generated by avaloha-kin-gen from sim/models: do not edit (rebuilt with the model).\n"
         "#include \"host/kin/chain.hpp\"\n\nnamespace avaloha::kin {\nnamespace {\n"
         "constexpr ChainSpec kChains[3] = {\n";
  for (const ArmWant& arm : wanted()) {
    src << "  ChainSpec{\"" << arm.arm << "\", " << arm.joints.size() << ",\n    {{\n";
    for (const std::string& jn : arm.joints) {
      const int j = id_of(m, mjOBJ_JOINT, jn);
      if (m->jnt_type[j] != mjJNT_HINGE) die(jn + " is not a hinge");
      if (!m->jnt_limited[j]) die(jn + " has no range; the IK needs limits");
      src << "      JointSpec{\"" << jn << "\", " << arr(d->xaxis + 3 * j, 3) << ", "
          << arr(d->xanchor + 3 * j, 3) << ", " << num(m->jnt_range[2 * j]) << ", "
          << num(m->jnt_range[2 * j + 1]) << "},\n";
    }
    src << "    }},\n    " << arm.frames.size() << ",\n    {{\n";
    for (const FrameWant& f : arm.frames) {
      const double* pos;
      const double* rot;
      int body;
      if (f.camera) {
        const int c = id_of(m, mjOBJ_CAMERA, f.name);
        pos = d->cam_xpos + 3 * c;
        rot = d->cam_xmat + 9 * c;
        body = m->cam_bodyid[c];
      } else {
        const int s = id_of(m, mjOBJ_SITE, f.name);
        pos = d->site_xpos + 3 * s;
        rot = d->site_xmat + 9 * s;
        body = m->site_bodyid[s];
      }
      check_ancestry(m, body, arm, f.name);
      src << "      FrameSpec{\"" << f.name << "\", "
          << (f.camera ? "FrameKind::kCamera" : "FrameKind::kSite") << ", " << arr(pos, 3)
          << ",\n                " << arr(rot, 9) << "},\n";
    }
    const int b = id_of(m, mjOBJ_SITE, arm.base_site);
    src << "    }},\n    0,\n    " << arr(d->site_xpos + 3 * b, 3) << ",\n    "
        << arr(d->site_xmat + 9 * b, 9) << "},\n";
  }
  src << "};\n}  // namespace\n\n"
         "const ChainSpec& builtin_chain_spec(ArmId arm) noexcept {\n"
         "  return kChains[static_cast<int>(arm)];\n}\n\n"
         "std::string_view builtin_chain_origin() noexcept {\n  return \""
      << origin << "\";\n}\n\n}  // namespace avaloha::kin\n";
  mj_deleteData(d);

  // Rewrite only on change, so an unchanged model does not rebuild what depends on it.
  const std::string text = src.str();
  {
    std::ifstream old(out, std::ios::binary);
    std::ostringstream s;
    s << old.rdbuf();
    if (old && s.str() == text) return 0;
  }
  const std::string tmp = out + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f << text;
    if (!f) die("cannot write " + tmp);
  }
  std::filesystem::rename(tmp, out);
  return 0;
}
