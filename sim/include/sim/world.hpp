// The simulated AV-ALOHA world: one task scene in MuJoCo 2.2, fixed control period, seeded starts,
// staged success, warnings as errors, full snapshots.
#pragma once

#include <mujoco/mujoco.h>

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "sim/task.hpp"

namespace avaloha::sim {

// Set-up errors (unknown task, missing model file, a model MuJoCo rejects). Never thrown by step.
class SimError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct WorldOptions {
  bool av_arm = true;     // false: the 2-arm scene (no AV arm, 14 joints, 4 cameras)
  std::string model_dir;  // empty: $AVALOHA_MODEL_DIR or the built-in sim/models
  int substeps = 20;      // physics steps of 2 ms per control step (0.04 s)
};

// A control period that is not a whole number of physics steps (World::set_control_period).
class PeriodError : public SimError {
 public:
  using SimError::SimError;
};

// Control-step outcome; the step path never throws.
enum class StepStatus : std::uint8_t {
  kOk,
  kBadControlLength,  // not 21 (or 14) values
  kNonFiniteControl,  // NaN or infinity
  kDiverged,          // MuJoCo flagged bad qpos/qvel/qacc (it would have reset the state)
  kBufferFull,        // contact or constraint buffer overflow: physics would silently change
  kFaulted,           // an earlier error; reset() first
};
const char* step_status_name(StepStatus s) noexcept;

// Joint order of controls and state: left arm 6 + gripper, right arm 6 + gripper, AV arm 7.
inline constexpr std::size_t kJoints3Arm = 21;
inline constexpr std::size_t kJoints2Arm = 14;
inline constexpr std::array<double, 6> kArmHome = {0, -0.082, 1.06, 0, -0.953, 0};
inline constexpr std::array<double, 7> kAvHome = {0, -0.8, 0.8, 0, 0.5, 0, 0};
// Gripper normalisation: finger position x [m] = 0.002 + 0.035 g, g = 0 closed .. 1 open.
inline constexpr double kFingerClosed = 0.002;
inline constexpr double kFingerSpan = 0.035;

struct Pose {
  std::array<double, 3> pos{};
  std::array<double, 4> quat{};  // w x y z
};
// A point given in the pose's frame, in the world's (with pos zero: a direction turned).
std::array<double, 3> world_point(const Pose& pose, const std::array<double, 3>& local) noexcept;

// Everything a step depends on, so restore + step reproduces bit for bit.
struct Snapshot {
  std::vector<double> qpos, qvel, act, ctrl, qacc_warmstart;
  double time = 0;
  std::int64_t steps = 0;
  int stage = 0;
  StageLatch latch{};
};

class World {
 public:
  World(std::string_view task, const WorldOptions& options = {});  // throws SimError
  ~World();
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  // Arms home, grippers open, objects drawn from a generator seeded with `seed` only.
  void reset(std::uint64_t seed);
  // Targets in joint order (rad; grippers normalised). Values beyond a joint's range are clamped.
  StepStatus set_controls(std::span<const double> targets) noexcept;
  // One control period: `substeps` physics steps, then the warnings check and the stage.
  StepStatus step() noexcept;

  std::size_t joint_count() const noexcept { return av_arm_ ? kJoints3Arm : kJoints2Arm; }
  // Joint positions / velocities in control order (grippers normalised).
  void joint_positions(std::span<double> out) const noexcept;
  void joint_velocities(std::span<double> out) const noexcept;
  std::size_t object_count() const noexcept { return objects_.size(); }
  std::string_view object_name(std::size_t i) const noexcept { return task_->objects[i].body; }
  Pose object_pose(std::size_t i) const noexcept;
  void set_object_pose(std::size_t i, const Pose& p) noexcept;  // for hand-placed test states
  // The world velocity (m/s) of the point `local` (in object i's frame) as of the last step: a
  // ball's centre, which its body origin is not.
  std::array<double, 3> object_point_velocity(std::size_t i,
                                              const std::array<double, 3>& local) const noexcept;
  // Places the arms (control order, grippers normalised) and recomputes kinematics and contacts.
  void set_joint_positions(std::span<const double> q) noexcept;
  // The whole MuJoCo qpos (arms, fingers, objects), and setting it for re-rendering a recorded
  // state; set_qpos returns false (and changes nothing) for a wrong length or a non-finite value.
  int qpos_count() const noexcept;
  bool set_qpos(std::span<const double> qpos) noexcept;
  // Recomputes contacts and the stage for the current state (after hand-placing).
  int refresh_stage() noexcept;
  // Whether any geom of the task's group `a` touches one of group `b` now (TaskInfo::groups by
  // name: "left", "right", "peg", "table"...); false for a name the task has not.
  bool touching(std::string_view a, std::string_view b) const noexcept;
  // Whether both fingers of a hand ("left", "right") touch the task object `object` (its body
  // or one under it): a grasp, not a finger brushing it.
  bool grasped(std::string_view hand, std::size_t object) const noexcept;
  // A site's pose in the world ("left_gripper_control"); nullopt for a site the model has not.
  std::optional<Pose> site_pose(std::string_view site) const noexcept;
  // The lowest point of a hand's ("left", "right") two fingers now, over every geom of their
  // links (a box's lowest corner, a sphere's bottom): how far they clear the table (z = 0).
  std::optional<std::array<double, 3>> lowest_finger_point(std::string_view hand) const noexcept;

  int stage() const noexcept { return stage_; }
  int max_stage() const noexcept { return task_->max_stage; }
  std::int64_t step_count() const noexcept { return steps_; }
  double time() const noexcept { return data_->time; }
  double control_period() const noexcept { return model_->opt.timestep * substeps_; }
  // A control period of `period_s`: that many physics steps of the model's timestep. Throws
  // PeriodError naming the period when it is not a whole number of them (a tick of another length
  // would keep another time than the loop's).
  void set_control_period(double period_s);
  const TaskInfo& task() const noexcept { return *task_; }
  bool has_av_arm() const noexcept { return av_arm_; }
  const std::string& last_error() const noexcept { return error_; }

  Snapshot snapshot() const;
  void restore(const Snapshot& s);

  const mjModel* model() const noexcept { return model_; }
  const mjData* data() const noexcept { return data_; }
  // The six (or four) task cameras, in the order overhead, worms_eye, wrist L/R, zed L/R.
  const std::vector<std::string>& camera_names() const noexcept { return cameras_; }

 private:
  class Contacts;
  void set_arm_qpos();
  StepStatus fail(StepStatus s, const std::string& why) noexcept;

  const TaskInfo* task_;
  bool av_arm_;
  int substeps_;
  mjModel* model_ = nullptr;
  mjData* data_ = nullptr;
  std::vector<int> ctrl_to_actuator_;
  std::vector<int> joint_qpos_, joint_dof_;  // per control joint
  struct Object {
    int qpos_adr;
    int body;
  };
  std::vector<Object> objects_;
  std::vector<std::vector<bool>> groups_;  // per task group: geom id -> member
  std::vector<std::string> cameras_;
  int stage_ = 0;
  StageLatch latch_{};
  std::int64_t steps_ = 0;
  bool faulted_ = false;
  std::string error_;
};

// The MJCF text of a task scene, composed from sim/models (throws SimError).
std::string compose_model(const TaskInfo& task, bool av_arm, const std::string& model_dir);
std::string default_model_dir();
// Routes MuJoCo's warnings into World::last_error and its fatal errors to stderr + exit(3).
void install_mujoco_handlers();

}  // namespace avaloha::sim
