// One IK question as a tool or a script asks it (which frame, from which joints, to a pose or a
// look-at point, with which solver and how many seeded restarts) and its answer; the joint-vector
// checks that go with it. `avaloha kin` parses flags into these and prints the answer.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"

namespace avaloha::kin {

struct IkQuery {
  std::string frame;                        // empty: the arm's IK frame
  std::optional<JointVector> start;         // empty: the arm's rest pose
  std::optional<Eigen::Vector3d> position;  // a pose target: where the frame goes ...
  std::optional<Eigen::Matrix3d> rotation;  // ... and how it turns (empty: as at the start)
  std::optional<Eigen::Vector3d> look_at;   // or a point for the frame to watch
  double distance = 0.35;                   // from this far (look_at), m
  std::string solver = "auto";              // auto: dls for the 7-DoF arm, grad for the others
  int ticks = 100, restarts = 20;
  std::uint64_t rng_seed = 1;
};

struct IkAnswer {
  int frame = 0;
  std::string solver;
  Pose target, reached;
  JointVector start, q;
  IkStatus status;
  std::vector<std::string> limited_joints;  // joints that sat on a limit
};

// Solves `query` on `chain`; throws std::invalid_argument naming the flag at fault (--frame,
// --look-at, --pos, --solver, --ticks, ...).
IkAnswer solve_query(const Chain& chain, const IkQuery& query);

// `values` as the chain's joint vector (degrees converted), each inside its range; throws
// std::invalid_argument naming `what`, the joint and its range.
JointVector joint_vector(const Chain& chain, const std::vector<double>& values, bool degrees,
                         const std::string& what);
// R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Matrix3d rotation_from_rpy(const Eigen::Vector3d& roll_pitch_yaw);
// A unit rotation from w, x, y, z; throws std::invalid_argument for a zero-length quaternion.
Eigen::Matrix3d rotation_from_quaternion(double w, double x, double y, double z);
// "waist,shoulder,..." in the chain's order.
std::string joint_names(const Chain& chain);

}  // namespace avaloha::kin
