#include "sim/world.hpp"

#include "hal/json_file.hpp"
#include "protocol/robot_description.hpp"

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

namespace avaloha::sim {
namespace {
namespace pr = protocol;

// The bodies of a hand's two fingers ("left" -> left_left_finger_link, left_right_finger_link);
// false where the model has no such hand.
bool finger_bodies(const mjModel* m, std::string_view hand, int (&bodies)[2]) noexcept {
  if (hand.size() > 16) return false;
  for (int f = 0; f < 2; ++f) {
    char name[64];
    std::snprintf(name, sizeof name, "%.*s_%s_finger_link", static_cast<int>(hand.size()),
                  hand.data(), f == 0 ? "left" : "right");
    if ((bodies[f] = mj_name2id(m, mjOBJ_BODY, name)) < 0) return false;
  }
  return true;
}

// Which controls are grippers (normalised 0 closed .. 1 open), from the robot description.
struct GripperControls {
  std::array<bool, 3 * pr::kDescribedJoints> is{};
  GripperControls() {
    for (const auto& a : pr::simulated_arms())
      if (a.has_gripper && a.first_control >= 0)
        is[static_cast<std::size_t>(a.first_control + a.joint_index("gripper"))] = true;
  }
};
bool is_gripper(std::size_t control) noexcept {
  static const GripperControls g;
  return control < g.is.size() && g.is[control];
}
// The arm whose controls hold `control`.
const pr::ArmDescription& arm_of_control(std::size_t control) noexcept {
  for (const auto& a : pr::simulated_arms())
    if (static_cast<std::size_t>(a.first_control) <= control &&
        control < static_cast<std::size_t>(a.first_control + pr::kDescribedJoints))
      return a;
  return pr::simulated_arms().front();
}

// MuJoCo reports warnings through a global hook; keep the last text for our error message
// instead of letting it print and carry on.
thread_local char g_last_warning[256] = "";
void capture_warning(const char* msg) {
  std::snprintf(g_last_warning, sizeof g_last_warning, "%s", msg);
}
// MuJoCo's default error handler waits for Enter before exiting, which hangs a terminal and
// wedges a script; an error there is fatal to the process either way, so say what and exit.
[[noreturn]] void report_error(const char* msg) {
  std::fprintf(stderr, "avaloha: MuJoCo error: %s\n", msg);
  std::fflush(stderr);
  std::_Exit(3);
}
struct WarningHook {
  WarningHook() {
    mju_user_warning = capture_warning;
    mju_user_error = report_error;
  }
};

std::string read_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    throw SimError("model file " + path +
                   " is missing; point --model-dir or AVALOHA_MODEL_DIR at "
                   "the repository's sim/models folder");
  }
  try {
    return hal::read_regular_file(path, "model file", hal::kMaxSettingsBytes);
  } catch (const hal::FileError& e) {
    throw SimError(e.what());
  }
}

void replace_all(std::string& s, const std::string& from, const std::string& to) {
  for (std::size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size())) {
    s.replace(at, from.size(), to);
  }
}

// Splits a fragment into its bodies and the part after the @TAIL marker.
std::pair<std::string, std::string> split_tail(const std::string& frag) {
  const std::string marker = "<!-- @TAIL -->";
  const auto at = frag.find(marker);
  if (at == std::string::npos) return {frag, ""};
  return {frag.substr(0, at), frag.substr(at + marker.size())};
}

void insert_at(std::string& doc, const std::string& marker, const std::string& text) {
  const auto at = doc.find(marker);
  if (at == std::string::npos) throw SimError("scene.xml lacks the marker " + marker);
  doc.insert(at, text);
}

}  // namespace

const char* step_status_name(StepStatus s) noexcept {
  switch (s) {
    case StepStatus::kOk:
      return "ok";
    case StepStatus::kBadControlLength:
      return "wrong number of controls";
    case StepStatus::kNonFiniteControl:
      return "non-finite control";
    case StepStatus::kDiverged:
      return "physics diverged";
    case StepStatus::kBufferFull:
      return "contact/constraint buffer full";
    case StepStatus::kFaulted:
      return "world faulted; reset first";
  }
  return "?";
}

void install_mujoco_handlers() {
  static WarningHook hook;
}

std::string default_model_dir() {
  if (const char* env = std::getenv("AVALOHA_MODEL_DIR"); env != nullptr && *env) return env;
  return AVALOHA_SOURCE_MODEL_DIR;
}

std::string compose_model(const TaskInfo& task, bool av_arm, const std::string& model_dir) {
  const std::string dir = model_dir.empty() ? default_model_dir() : model_dir;
  std::string doc = read_file(dir + "/scene.xml");
  const std::string arm = read_file(dir + "/arm.xml");
  std::string bodies, tails;
  struct Side {
    const char* side;
    const char* pos;
    const char* quat;
    const char* yaw;
  };
  for (const Side& s : {Side{"left", "-0.469 0.032 0.02", "1 0 0 0", "1.5708"},
                        Side{"right", "0.469 0.032 0.02", "0 0 0 1", "-1.5708"}}) {
    std::string a = arm;
    replace_all(a, "${side}", s.side);
    replace_all(a, "${pos}", s.pos);
    replace_all(a, "${quat}", s.quat);
    replace_all(a, "${ctrl_yaw}", s.yaw);
    auto [b, t] = split_tail(a);
    bodies += b;
    tails += t;
  }
  if (av_arm) {
    auto [b, t] = split_tail(read_file(dir + "/av_arm.xml"));
    bodies += b;
    tails += t;
  }
  insert_at(doc, "<!-- @ARMS -->", bodies);
  insert_at(doc, "<!-- @TASK -->", read_file(dir + "/" + std::string(task.model_file)));
  insert_at(doc, "<!-- @TAIL -->", tails);
  return doc;
}

class World::Contacts : public ContactQuery {
 public:
  explicit Contacts(const World& w) : w_(w) {}
  bool touching(int a, int b) const override {
    const auto& ga = w_.groups_[static_cast<std::size_t>(a)];
    const auto& gb = w_.groups_[static_cast<std::size_t>(b)];
    for (int i = 0; i < w_.data_->ncon; ++i) {
      const auto g1 = static_cast<std::size_t>(w_.data_->contact[i].geom1);
      const auto g2 = static_cast<std::size_t>(w_.data_->contact[i].geom2);
      if ((ga[g1] && gb[g2]) || (ga[g2] && gb[g1])) return true;
    }
    return false;
  }

 private:
  const World& w_;
};

void World::set_control_period(double period_s) {
  const double step = model_->opt.timestep;
  const double steps = period_s / step;
  const long whole = std::lround(steps);
  if (!(period_s > 0) || whole < 1 || std::abs(steps - static_cast<double>(whole)) > 1e-6) {
    char why[200];
    std::snprintf(why, sizeof why,
                  "a tick of %.6g ms (the loop's period) is not a whole number of the model's "
                  "%.6g ms physics steps: use a multiple of %.6g ms",
                  period_s * 1e3, step * 1e3, step * 1e3);
    throw PeriodError(why);
  }
  substeps_ = static_cast<int>(whole);
}

World::World(std::string_view task, const WorldOptions& options)
    : task_(find_task(task)), av_arm_(options.av_arm), substeps_(options.substeps) {
  install_mujoco_handlers();
  if (task_ == nullptr) {
    throw SimError("unknown task '" + std::string(task) + "'; tasks: " + std::string(task_names()));
  }
  if (substeps_ < 1) throw SimError("substeps must be at least 1");
  const std::string xml = compose_model(*task_, av_arm_, options.model_dir);
  auto vfs = std::make_unique<mjVFS>();  // about 2 MB: never on the stack
  mj_defaultVFS(vfs.get());
  const std::string name = std::string(task_->name) + ".xml";
  if (mj_makeEmptyFileVFS(vfs.get(), name.c_str(), static_cast<int>(xml.size())) != 0) {
    throw SimError("cannot stage the model in MuJoCo's virtual file system");
  }
  std::memcpy(vfs->filedata[mj_findFileVFS(vfs.get(), name.c_str())], xml.data(), xml.size());
  char err[1024] = "";
  model_ = mj_loadXML(name.c_str(), vfs.get(), err, sizeof err);
  mj_deleteVFS(vfs.get());
  if (model_ == nullptr) {
    throw SimError("task " + std::string(task_->name) + ": MuJoCo rejected the model: " + err);
  }
  data_ = mj_makeData(model_);

  // Control order -> actuators and state joints.
  auto actuator = [&](const std::string& n) {
    const int id = mj_name2id(model_, mjOBJ_ACTUATOR, n.c_str());
    if (id < 0) throw SimError("model has no actuator " + n);
    return id;
  };
  auto joint = [&](const std::string& n) {
    const int id = mj_name2id(model_, mjOBJ_JOINT, n.c_str());
    if (id < 0) throw SimError("model has no joint " + n);
    joint_qpos_.push_back(model_->jnt_qposadr[id]);
    joint_dof_.push_back(model_->jnt_dofadr[id]);
  };
  // The control order is the robot description's: left, right (six joints, then the gripper's
  // actuator driving the finger joint), then the AV arm's seven.
  for (const auto& arm : protocol::simulated_arms()) {
    if (arm.role == protocol::ArmRole::kActiveVision) {
      if (!av_arm_) continue;
      for (const auto j : arm.model_joints) {
        ctrl_to_actuator_.push_back(actuator(std::string(j)));
        joint(std::string(j));
      }
      continue;
    }
    const std::string side(arm.name);
    for (std::size_t j = 0; j + 1 < arm.model_joints.size(); ++j) {
      ctrl_to_actuator_.push_back(actuator(std::string(arm.model_joints[j])));
      joint(std::string(arm.model_joints[j]));
    }
    ctrl_to_actuator_.push_back(actuator(std::string(arm.model_joints.back())));
    joint(side + "_" + side + "_finger");
  }
  for (const auto& o : task_->objects) {
    const int j = mj_name2id(model_, mjOBJ_JOINT, std::string(o.joint).c_str());
    const int b = mj_name2id(model_, mjOBJ_BODY, std::string(o.body).c_str());
    if (j < 0 || b < 0) throw SimError("task model lacks object " + std::string(o.body));
    objects_.push_back({model_->jnt_qposadr[j], b});
  }
  for (const auto& g : task_->groups) {
    std::vector<bool> member(static_cast<std::size_t>(model_->ngeom), false);
    for (int i = 0; i < model_->ngeom; ++i) {
      const char* n = mj_id2name(model_, mjOBJ_GEOM, i);
      if (n == nullptr) continue;
      const std::string_view geom(n);
      member[static_cast<std::size_t>(i)] =
          g.prefix ? geom.substr(0, g.pattern.size()) == g.pattern : geom == g.pattern;
    }
    groups_.push_back(std::move(member));
  }
  for (const auto& c : protocol::cameras())
    if (av_arm_ || !c.on_av_arm) cameras_.emplace_back(c.name);
  reset(0);
}

World::~World() {
  if (data_) mj_deleteData(data_);
  if (model_) mj_deleteModel(model_);
}

void World::set_arm_qpos() {
  const double open = kFingerClosed + kFingerSpan;
  for (const auto& arm : pr::simulated_arms()) {
    if (arm.role != pr::ArmRole::kFollower) continue;
    const int gripper = arm.joint_index("gripper");
    for (int j = 0; j < gripper; ++j) {
      const auto c = static_cast<std::size_t>(arm.first_control + j);
      data_->qpos[joint_qpos_[c]] = kArmHome[static_cast<std::size_t>(j)];
      data_->ctrl[ctrl_to_actuator_[c]] = kArmHome[static_cast<std::size_t>(j)];
    }
    const auto g = static_cast<std::size_t>(arm.first_control + gripper);
    data_->ctrl[ctrl_to_actuator_[g]] = open;
    // Both fingers of the gripper: the coupled partner follows the equality.
    for (const std::string f : {"_left_finger", "_right_finger"}) {
      const int id = mj_name2id(model_, mjOBJ_JOINT, (std::string(arm.name) + f).c_str());
      data_->qpos[model_->jnt_qposadr[id]] = open;
    }
  }
  if (av_arm_) {
    for (std::size_t j = 0; j < 7; ++j) {
      data_->qpos[joint_qpos_[14 + j]] = kAvHome[j];
      data_->ctrl[ctrl_to_actuator_[14 + j]] = kAvHome[j];
    }
  }
}

void World::reset(std::uint64_t seed) {
  mj_resetData(model_, data_);
  set_arm_qpos();
  std::mt19937_64 rng(seed);
  auto draw = [&rng](double a, double b) {
    return a == b ? a : std::uniform_real_distribution<double>(a, b)(rng);
  };
  for (std::size_t i = 0; i < objects_.size(); ++i) {
    const auto& o = task_->objects[i];
    double* q = data_->qpos + objects_[i].qpos_adr;
    if (o.same_as >= 0) {
      std::memcpy(q, data_->qpos + objects_[static_cast<std::size_t>(o.same_as)].qpos_adr,
                  3 * sizeof(double));
    } else {
      q[0] = draw(o.x0, o.x1);
      q[1] = draw(o.y0, o.y1);
      q[2] = draw(o.z0, o.z1);
    }
    q[3] = 1;
    q[4] = q[5] = q[6] = 0;
  }
  // Keep warnings from the previous episode from counting against this one.
  for (auto& w : data_->warning)
    w = mjWarningStat{};
  mj_forward(model_, data_);
  steps_ = 0;
  latch_ = {};
  faulted_ = false;
  error_.clear();
  stage_ = 0;
  refresh_stage();
}

StepStatus World::fail(StepStatus s, const std::string& why) noexcept {
  error_ = why;
  if (s == StepStatus::kDiverged || s == StepStatus::kBufferFull) faulted_ = true;
  return s;
}

StepStatus World::set_controls(std::span<const double> t) noexcept {
  if (t.size() != joint_count()) {
    return fail(StepStatus::kBadControlLength,
                "expected " + std::to_string(joint_count()) +
                    " joint targets (left arm 6 + gripper, right arm 6 + gripper" +
                    (av_arm_ ? ", AV arm 7" : "") + "), got " + std::to_string(t.size()));
  }
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (!std::isfinite(t[i])) {
      return fail(StepStatus::kNonFiniteControl,
                  "control " + std::to_string(i) + " (" +
                      mj_id2name(model_, mjOBJ_ACTUATOR, ctrl_to_actuator_[i]) +
                      ") is not finite; the previous targets stay");
    }
  }
  for (std::size_t i = 0; i < t.size(); ++i) {
    const bool gripper = is_gripper(i);
    data_->ctrl[ctrl_to_actuator_[i]] = gripper ? kFingerClosed + kFingerSpan * t[i] : t[i];
  }
  return StepStatus::kOk;
}

StepStatus World::step() noexcept {
  if (faulted_) return StepStatus::kFaulted;
  for (int k = 0; k < substeps_; ++k) {
    mj_step(model_, data_);
    const auto& w = data_->warning;
    const int diverged =
        w[mjWARN_BADQACC].number + w[mjWARN_BADQVEL].number + w[mjWARN_BADQPOS].number;
    const int full = w[mjWARN_CONTACTFULL].number + w[mjWARN_CNSTRFULL].number;
    if (diverged > 0 || full > 0) {
      return fail(diverged > 0 ? StepStatus::kDiverged : StepStatus::kBufferFull,
                  "control step " + std::to_string(steps_) + ", physics substep " +
                      std::to_string(k) + ": " + g_last_warning);
    }
  }
  ++steps_;
  refresh_stage();
  return StepStatus::kOk;
}

bool World::touching(std::string_view a, std::string_view b) const noexcept {
  int ia = -1, ib = -1;
  for (std::size_t g = 0; g < task_->groups.size(); ++g) {
    if (task_->groups[g].name == a) ia = static_cast<int>(g);
    if (task_->groups[g].name == b) ib = static_cast<int>(g);
  }
  if (ia < 0 || ib < 0) return false;
  return Contacts(*this).touching(ia, ib);
}

bool World::grasped(std::string_view hand, std::size_t object) const noexcept {
  int fingers[2] = {-1, -1};
  if (object >= objects_.size() || !finger_bodies(model_, hand, fingers)) return false;
  const int target = objects_[object].body;
  const auto on_object = [&](int body) {
    for (; body > 0; body = model_->body_parentid[body])
      if (body == target) return true;
    return false;
  };
  bool touch[2] = {false, false};
  for (int c = 0; c < data_->ncon; ++c) {
    const int b1 = model_->geom_bodyid[data_->contact[c].geom1];
    const int b2 = model_->geom_bodyid[data_->contact[c].geom2];
    for (int f = 0; f < 2; ++f)
      if ((b1 == fingers[f] && on_object(b2)) || (b2 == fingers[f] && on_object(b1)))
        touch[f] = true;
  }
  return touch[0] && touch[1];
}

std::optional<Pose> World::site_pose(std::string_view site) const noexcept {
  char name[128];
  if (site.size() >= sizeof name) return std::nullopt;
  std::memcpy(name, site.data(), site.size());
  name[site.size()] = '\0';
  const int id = mj_name2id(model_, mjOBJ_SITE, name);
  if (id < 0) return std::nullopt;
  Pose p;
  std::memcpy(p.pos.data(), data_->site_xpos + 3 * id, 3 * sizeof(double));
  mju_mat2Quat(p.quat.data(), data_->site_xmat + 9 * id);
  return p;
}

std::optional<std::array<double, 3>> World::lowest_finger_point(
    std::string_view hand) const noexcept {
  int bodies[2] = {-1, -1};
  if (!finger_bodies(model_, hand, bodies)) return std::nullopt;
  std::optional<std::array<double, 3>> low;
  auto consider = [&](const double* p) {
    if (!low || p[2] < (*low)[2]) low = std::array<double, 3>{p[0], p[1], p[2]};
  };
  for (int g = 0; g < model_->ngeom; ++g) {
    const int b = model_->geom_bodyid[g];
    if (b != bodies[0] && b != bodies[1]) continue;
    const double* c = data_->geom_xpos + 3 * g;
    const double* r = data_->geom_xmat + 9 * g;  // row-major: column k is the geom's axis k
    const double* s = model_->geom_size + 3 * g;
    if (model_->geom_type[g] == mjGEOM_BOX) {
      for (int corner = 0; corner < 8; ++corner) {
        double p[3] = {c[0], c[1], c[2]};
        for (int k = 0; k < 3; ++k) {
          const double e = ((corner >> k) & 1 ? 1 : -1) * s[k];
          for (int i = 0; i < 3; ++i)
            p[i] += e * r[3 * i + k];
        }
        consider(p);
      }
    } else {
      // A sphere's bottom; anything else, its bounding sphere's (never higher than the geom).
      const double radius = model_->geom_type[g] == mjGEOM_SPHERE ? s[0] : model_->geom_rbound[g];
      const double p[3] = {c[0], c[1], c[2] - radius};
      consider(p);
    }
  }
  return low;
}

int World::refresh_stage() noexcept {
  Contacts c(*this);
  stage_ = task_->stage(c, latch_);
  return stage_;
}

void World::joint_positions(std::span<double> out) const noexcept {
  for (std::size_t i = 0; i < joint_count() && i < out.size(); ++i) {
    const double q = data_->qpos[joint_qpos_[i]];
    out[i] = is_gripper(i) ? (q - kFingerClosed) / kFingerSpan : q;
  }
}

void World::joint_velocities(std::span<double> out) const noexcept {
  for (std::size_t i = 0; i < joint_count() && i < out.size(); ++i) {
    const double v = data_->qvel[joint_dof_[i]];
    out[i] = is_gripper(i) ? v / kFingerSpan : v;
  }
}

Pose World::object_pose(std::size_t i) const noexcept {
  Pose p;
  const double* q = data_->qpos + objects_[i].qpos_adr;
  std::memcpy(p.pos.data(), q, 3 * sizeof(double));
  std::memcpy(p.quat.data(), q + 3, 4 * sizeof(double));
  return p;
}

std::array<double, 3> world_point(const Pose& pose, const std::array<double, 3>& local) noexcept {
  std::array<double, 3> r;
  mju_rotVecQuat(r.data(), local.data(), pose.quat.data());
  return {pose.pos[0] + r[0], pose.pos[1] + r[1], pose.pos[2] + r[2]};
}

std::array<double, 3> World::object_point_velocity(
    std::size_t i, const std::array<double, 3>& local) const noexcept {
  // The body's 6D velocity at its centre of mass, world-oriented (rotation first), then the
  // lever arm from there to the point.
  const int b = objects_[i].body;
  mjtNum v[6];
  mj_objectVelocity(model_, data_, mjOBJ_BODY, b, v, 0);
  mjtNum arm[3];
  mju_rotVecMat(arm, local.data(), data_->xmat + 9 * b);
  for (int k = 0; k < 3; ++k)
    arm[k] += data_->xpos[3 * b + k] - data_->xipos[3 * b + k];
  mjtNum spin[3];
  mju_cross(spin, v, arm);
  return {v[3] + spin[0], v[4] + spin[1], v[5] + spin[2]};
}

void World::set_object_pose(std::size_t i, const Pose& p) noexcept {
  double* q = data_->qpos + objects_[i].qpos_adr;
  std::memcpy(q, p.pos.data(), 3 * sizeof(double));
  std::memcpy(q + 3, p.quat.data(), 4 * sizeof(double));
  mj_forward(model_, data_);
}

void World::set_joint_positions(std::span<const double> q) noexcept {
  for (std::size_t i = 0; i < joint_count() && i < q.size(); ++i) {
    const bool gripper = is_gripper(i);
    const double v = gripper ? kFingerClosed + kFingerSpan * q[i] : q[i];
    data_->qpos[joint_qpos_[i]] = v;
    if (gripper) {
      // The coupled partner finger, which the equality would pull along.
      const auto& arm = arm_of_control(i);
      const std::string other =
          std::string(arm.name) + (arm.side == pr::Side::kLeft ? "_right_finger" : "_left_finger");
      const int id = mj_name2id(model_, mjOBJ_JOINT, other.c_str());
      if (id >= 0) data_->qpos[model_->jnt_qposadr[id]] = v;
    }
  }
  mj_forward(model_, data_);
}

int World::qpos_count() const noexcept {
  return model_->nq;
}

bool World::set_qpos(std::span<const double> qpos) noexcept {
  if (qpos.size() != static_cast<std::size_t>(model_->nq)) return false;
  for (double v : qpos)
    if (!std::isfinite(v)) return false;
  std::memcpy(data_->qpos, qpos.data(), qpos.size() * sizeof(double));
  mj_forward(model_, data_);
  return true;
}

Snapshot World::snapshot() const {
  Snapshot s;
  s.qpos.assign(data_->qpos, data_->qpos + model_->nq);
  s.qvel.assign(data_->qvel, data_->qvel + model_->nv);
  s.act.assign(data_->act, data_->act + model_->na);
  s.ctrl.assign(data_->ctrl, data_->ctrl + model_->nu);
  s.qacc_warmstart.assign(data_->qacc_warmstart, data_->qacc_warmstart + model_->nv);
  s.time = data_->time;
  s.steps = steps_;
  s.stage = stage_;
  s.latch = latch_;
  return s;
}

void World::restore(const Snapshot& s) {
  if (s.qpos.size() != static_cast<std::size_t>(model_->nq) ||
      s.qvel.size() != static_cast<std::size_t>(model_->nv)) {
    throw SimError("snapshot is from another model (nq " + std::to_string(s.qpos.size()) +
                   ", this model " + std::to_string(model_->nq) + ")");
  }
  std::memcpy(data_->qpos, s.qpos.data(), s.qpos.size() * sizeof(double));
  std::memcpy(data_->qvel, s.qvel.data(), s.qvel.size() * sizeof(double));
  std::memcpy(data_->act, s.act.data(), s.act.size() * sizeof(double));
  std::memcpy(data_->ctrl, s.ctrl.data(), s.ctrl.size() * sizeof(double));
  std::memcpy(data_->qacc_warmstart, s.qacc_warmstart.data(),
              s.qacc_warmstart.size() * sizeof(double));
  data_->time = s.time;
  steps_ = s.steps;
  latch_ = s.latch;
  faulted_ = false;
  mj_forward(model_, data_);
  stage_ = s.stage;
}

}  // namespace avaloha::sim
