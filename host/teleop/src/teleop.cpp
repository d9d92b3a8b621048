// Teleoperation: message conventions, the input gate and the teleop controller.
#include "host/teleop.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace avaloha::host::teleop {

namespace {

// WebXR -> robot: -z forward -> +x, +x right -> -y, +y up -> +z.
Eigen::Matrix3d basis() noexcept {
  Eigen::Matrix3d g;
  g << 0, 0, -1, -1, 0, 0, 0, 1, 0;
  return g;
}

bool finite(const XrPose& p) noexcept {
  for (double v : p.position)
    if (!std::isfinite(v)) return false;
  double n = 0;
  for (double v : p.orientation) {
    if (!std::isfinite(v)) return false;
    n += v * v;
  }
  return std::abs(n - 1.0) < 1e-3;  // a unit quaternion (float32 on the wire keeps ~1e-7)
}

// The frame turned about the world's z only, so that its z axis is vertical (the minimal
// rotation taking its z to world z, applied on the left: its heading is kept).
Eigen::Matrix3d levelled(const Eigen::Matrix3d& r) noexcept {
  const Eigen::Vector3d z = r.col(2);
  if (z.z() < -0.999) return r;  // upside down: no heading to keep; leave it
  return Eigen::Quaterniond::FromTwoVectors(z, Eigen::Vector3d::UnitZ()).toRotationMatrix() * r;
}

// A pose goal for the IK stage (gripper < 0: keep the last).
CartesianTarget pose_target(const kin::Pose& p, double gripper) noexcept {
  CartesianTarget c;
  const Eigen::Quaterniond q = kin::quaternion(p);
  c.kind = CartesianTarget::Kind::kPose;
  c.position = {p.pos.x(), p.pos.y(), p.pos.z()};
  c.orientation = {q.w(), q.x(), q.y(), q.z()};
  c.gripper = gripper;
  return c;
}

double angle_between(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) noexcept {
  return kin::rotation_error(a, b).norm();
}

std::span<const double> joints_of(const hal::JointState& s) noexcept {
  return std::span<const double>(s.position.data(), static_cast<std::size_t>(s.count));
}

// `from` moved toward `to` by at most `max_rad` of rotation and `max_m` of travel.
kin::Pose step_toward(const kin::Pose& from, const kin::Pose& to, double max_rad,
                      double max_m) noexcept {
  kin::Pose out = to;
  const Eigen::Vector3d d = to.pos - from.pos;
  if (d.norm() > max_m) out.pos = from.pos + d * (max_m / d.norm());
  const double angle = angle_between(from.rot, to.rot);
  if (angle > max_rad) {
    const Eigen::Quaterniond a(from.rot), b(to.rot);
    out.rot = a.slerp(max_rad / angle, b).toRotationMatrix();
  }
  return out;
}

}  // namespace

kin::Pose to_robot(const XrPose& p) noexcept {
  const Eigen::Matrix3d g = basis();
  const Eigen::Quaterniond q(p.orientation[3], p.orientation[0], p.orientation[1],
                             p.orientation[2]);
  kin::Pose out;
  out.pos = g * Eigen::Vector3d(p.position[0], p.position[1], p.position[2]);
  out.rot = g * q.normalized().toRotationMatrix() * g.transpose();
  return out;
}

XrPose from_robot(const kin::Pose& p) noexcept {
  const Eigen::Matrix3d g = basis();
  const Eigen::Vector3d pos = g.transpose() * p.pos;
  const Eigen::Quaterniond q(g.transpose() * p.rot * g);
  return XrPose{{pos.x(), pos.y(), pos.z()}, {q.x(), q.y(), q.z(), q.w()}};
}

kin::Pose grip_to_site(int side) noexcept {
  kin::Pose o;
  o.rot = Eigen::AngleAxisd(side == 0 ? M_PI / 2 : -M_PI / 2, Eigen::Vector3d::UnitZ())
              .toRotationMatrix();
  return o;
}

kin::Pose end_effector(const kin::Chain& chain, std::span<const double> q) noexcept {
  kin::JointVector v(chain.dof());
  for (int j = 0; j < chain.dof(); ++j)
    v[j] = q[static_cast<std::size_t>(j)];
  return chain.fk(v, chain.ee_frame());
}

const char* const* message_columns() noexcept {
  static const char* const kColumns[kMessageWidth] = {
      "seq",          "stamp_ms",      "head_px",   "head_py",    "head_pz",  "head_qx",
      "head_qy",      "head_qz",       "head_qw",   "left_px",    "left_py",  "left_pz",
      "left_qx",      "left_qy",       "left_qz",   "left_qw",    "right_px", "right_py",
      "right_pz",     "right_qx",      "right_qy",  "right_qz",   "right_qw", "tracked",
      "trigger_left", "trigger_right", "grip_left", "grip_right", "buttons",  "reserved"};
  return kColumns;
}

void to_row(const Message& m, std::span<double> row) noexcept {
  if (row.size() < static_cast<std::size_t>(kMessageWidth)) return;
  std::size_t k = 0;
  row[k++] = static_cast<double>(m.seq);
  row[k++] = m.stamp_ms;
  for (const XrPose* p : {&m.head, &m.left, &m.right}) {
    for (double v : p->position)
      row[k++] = v;
    for (double v : p->orientation)
      row[k++] = v;
  }
  row[k++] = m.tracked;
  row[k++] = m.trigger[0];
  row[k++] = m.trigger[1];
  row[k++] = m.grip[0];
  row[k++] = m.grip[1];
  row[k++] = static_cast<double>(m.buttons);
  row[k++] = 0.0;
}

bool from_row(std::span<const double> row, Message& m) noexcept {
  if (row.size() != static_cast<std::size_t>(kMessageWidth)) return false;
  const auto whole = [](double v, double hi) {
    return std::isfinite(v) && v >= 0 && v <= hi && v == std::floor(v);
  };
  if (!whole(row[0], 9.0e15) || !whole(row[23], 7) || !whole(row[28], 4294967295.0)) return false;
  std::size_t k = 0;
  m.seq = static_cast<std::int64_t>(row[k++]);
  m.stamp_ms = row[k++];
  for (XrPose* p : {&m.head, &m.left, &m.right}) {
    for (double& v : p->position)
      v = row[k++];
    for (double& v : p->orientation)
      v = row[k++];
  }
  m.tracked = static_cast<std::uint8_t>(row[k++]);
  m.trigger = {row[k], row[k + 1]};
  m.grip = {row[k + 2], row[k + 3]};
  m.buttons = static_cast<std::uint32_t>(row[k + 4]);
  return true;
}

TraceSource::TraceSource(std::vector<TimedMessage> messages) : messages_(std::move(messages)) {
  if (!std::is_sorted(
          messages_.begin(), messages_.end(),
          [](const TimedMessage& a, const TimedMessage& b) { return a.arrive_ns < b.arrive_ns; }))
    throw std::invalid_argument("teleop trace: arrival times must not go back");
}

bool TraceSource::poll(std::int64_t now_ns, Message& out, std::int64_t& arrived_ns) noexcept {
  if (next_ >= messages_.size() || messages_[next_].arrive_ns - base_ns_ > now_ns) return false;
  arrived_ns = messages_[next_].arrive_ns - base_ns_;
  out = messages_[next_++].message;
  return true;
}

const char* rejection_name(Rejection r) noexcept {
  switch (r) {
    case Rejection::kNone:
      return "accepted";
    case Rejection::kNonFinite:
      return "non-finite";
    case Rejection::kOutOfOrder:
      return "out of order";
    case Rejection::kJump:
      return "jump";
    case Rejection::kRange:
      return "out of range";
  }
  return "?";
}

Rejection InputGate::check(const Message& m, std::int64_t arrived_ns) noexcept {
  discontinuity_ = false;
  const auto reject = [this](Rejection r) {
    switch (r) {
      case Rejection::kNonFinite:
        ++counters_.non_finite;
        break;
      case Rejection::kOutOfOrder:
        ++counters_.out_of_order;
        break;
      case Rejection::kJump:
        ++counters_.jumps;
        jumped_ = true;
        break;
      case Rejection::kRange:
        ++counters_.out_of_range;
        break;
      case Rejection::kNone:
        break;
    }
    return r;
  };
  if (!std::isfinite(m.stamp_ms) || !finite(m.head) || !finite(m.left) || !finite(m.right))
    return reject(Rejection::kNonFinite);
  for (double v : {m.trigger[0], m.trigger[1], m.grip[0], m.grip[1]}) {
    if (!std::isfinite(v)) return reject(Rejection::kNonFinite);
    if (v < 0 || v > 1) return reject(Rejection::kRange);
  }
  if (last_) {
    if (m.seq <= last_->seq) return reject(Rejection::kOutOfOrder);
    // The host's clock, not the page's (see the header).
    const double dt = std::max(static_cast<double>(arrived_ns - last_arrived_ns_) / 1e6,
                               limits_.min_interval_ms) /
                      1e3;
    const std::pair<const XrPose*, const XrPose*> pairs[] = {
        {&m.head, &last_->head}, {&m.left, &last_->left}, {&m.right, &last_->right}};
    const std::uint8_t bits[] = {kHeadTracked, kLeftTracked, kRightTracked};
    for (int i = 0; i < 3; ++i) {
      // A pose that was not tracked in either message is not compared (it may be anything).
      if (!(m.tracked & bits[i]) || !(last_->tracked & bits[i])) continue;
      const kin::Pose a = to_robot(*pairs[i].first), b = to_robot(*pairs[i].second);
      if ((a.pos - b.pos).norm() > limits_.max_speed * dt + limits_.slack_m ||
          angle_between(a.rot, b.rot) > limits_.max_angular_speed * dt + limits_.slack_rad)
        return reject(Rejection::kJump);
    }
  }
  last_ = m;
  last_arrived_ns_ = arrived_ns;
  ++counters_.accepted;
  discontinuity_ = jumped_;
  jumped_ = false;
  return Rejection::kNone;
}

const char* phase_name(Phase p) noexcept {
  switch (p) {
    case Phase::kWaiting:
      return "waiting";
    case Phase::kRecording:
      return "recording";
    case Phase::kSaved:
      return "saved";
    case Phase::kDiscarded:
      return "discarded";
    case Phase::kLost:
      return "input lost";
  }
  return "?";
}

TeleopController::TeleopController(const TeleopArms& arms, const TeleopParams& params,
                                   Source& source, std::size_t log_capacity)
    : arms_(arms), params_(params), source_(source), gate_(params.gate) {
  log_.reserve(log_capacity);
}

void TeleopController::start(const TickInput& first) {
  const int n = static_cast<int>(first.arms.size());
  const auto check = [n](int a, const char* what) {
    if (a >= n)
      throw std::invalid_argument(std::string("teleop: ") + what + " arm " + std::to_string(a) +
                                  " is not a loop arm");
  };
  check(arms_.av, "AV");
  for (int s = 0; s < 2; ++s) {
    check(arms_.follower[s], "follower");
    check(arms_.leader[s], "leader");
  }
  if (params_.head && arms_.av < 0)
    throw std::invalid_argument("teleop: the head drives the AV arm, and this run has none");
  if (params_.hands == Hands::kLeaders)
    for (int s = 0; s < 2; ++s) {
      const int f = arms_.follower[s], l = arms_.leader[s];
      if (f < 0) continue;
      if (l < 0)
        throw std::invalid_argument(
            "teleop: hands \"leaders\" needs the leader arms (leader_left, leader_right)");
      if (first.arms[l].count != first.arms[f].count)
        throw std::invalid_argument("teleop: a leader has " + std::to_string(first.arms[l].count) +
                                    " joints, its follower " + std::to_string(first.arms[f].count));
    }
  if (arms_.av >= 0) av_chain_.emplace(kin::Chain::builtin(kin::ArmId::kMiddle));
  for (int s = 0; s < 2; ++s)
    if (arms_.follower[s] >= 0)
      hand_chains_[s].emplace(kin::Chain::builtin(s == 0 ? kin::ArmId::kLeft : kin::ArmId::kRight));
  status_ = Status{};
  status_.shared = params_.shared;
  first_tick_ = -1;
  zero_ns_ = first.now_ns;
  head_goal_.reset();
  hand_goal_ = {};
  if (params_.shared) {
    // Another controller drives from the first tick; the episode is the whole run.
    status_.phase = Phase::kRecording;
    first_tick_ = first.tick;
    recording_since_ns_ = 0;
  }
  // Leader grippers already shut when the session begins must open before a squeeze counts.
  leaders_were_closed_ = params_.hands == Hands::kLeaders;
  leader_hold_ = {};
  leader_closed_ = {true, true};
  for (int s = 0; s < 2 && params_.hands == Hands::kLeaders; ++s) {
    const int l = arms_.leader[s];
    if (arms_.follower[s] >= 0 && l >= 0)
      leaders_were_closed_ =
          leaders_were_closed_ &&
          first.arms[l].position[first.arms[l].count - 1] < params_.leader_closed;
  }
}

kin::Pose TeleopController::commanded(const TickInput& in, int arm) const noexcept {
  // A loop that gives no targets (a test's own TickInput): the measured joints.
  const auto q = in.targets.size() > static_cast<std::size_t>(arm)
                     ? std::span<const double>(in.targets[static_cast<std::size_t>(arm)])
                     : joints_of(in.arms[static_cast<std::size_t>(arm)]);
  return arm == arms_.av ? fk_av(q) : fk_hand(arm == arms_.follower[0] ? 0 : 1, q);
}

void TeleopController::anchor(Anchor& a, const kin::Pose& input, const kin::Pose& robot,
                              bool level) noexcept {
  a.set = true;
  a.input = input;
  a.robot = robot;
  // Heading alignment: the input's yaw turned into the robot frame's yaw (both levelled, as the
  // original's align_rotation_to_z_axis), so turning the head about gravity turns the camera
  // about gravity.
  a.yaw = level ? Eigen::Matrix3d(levelled(robot.rot) * levelled(input.rot).transpose())
                : Eigen::Matrix3d(robot.rot * input.rot.transpose());
  ++status_.reanchors;
}

// The input's motion since engagement, in the robot's frame: p = p_r0 + Y (p - p_i0),
// R = Y R R_i0^T Y^T R_r0. At engagement it gives the robot's pose (no jump); with both anchors
// level it is the original's T_cam0 · T_head0^-1 · T_head.
kin::Pose TeleopController::map(const Anchor& a, const kin::Pose& input) const noexcept {
  kin::Pose out;
  out.pos = a.robot.pos + a.yaw * (input.pos - a.input.pos);
  out.rot = a.yaw * input.rot * a.input.rot.transpose() * a.yaw.transpose() * a.robot.rot;
  return out;
}

void TeleopController::take_messages(const TickInput& in) noexcept {
  Message m;
  const std::int64_t now = in.now_ns - zero_ns_;
  std::int64_t arrived = 0;
  while (source_.poll(now, m, arrived)) {
    const Rejection r = gate_.check(m, arrived);
    // The arrival, not this poll: a replay delivers it at the same tick, and the age watchdog
    // and the latency instruments count from it.
    if (log_.size() < log_.capacity())
      log_.push_back(LoggedMessage{in.tick, arrived, r, m});
    else
      ++log_dropped_;
    if (r != Rejection::kNone) continue;
    pressed_ |= m.buttons & ~last_buttons_;
    last_buttons_ = m.buttons;
    newest_ = m;
    newest_arrive_ns_ = arrived;
    have_input_ = true;
    new_input_ = true;
    if (gate_.discontinuity()) reanchor_all_ = true;  // tracking jumped: start the mapping afresh
  }
  status_.gate = gate_.counters();
  status_.input = have_input_;
  status_.age_ms = have_input_ ? static_cast<double>(now - newest_arrive_ns_) / 1e6 : 0.0;
  status_.stale = !have_input_ || status_.age_ms > params_.stale_ms;
}

void TeleopController::copy_leaders(const TickInput& in, Command& out) noexcept {
  for (int s = 0; s < 2; ++s) {
    const int f = arms_.follower[s], l = arms_.leader[s];
    if (f < 0 || l < 0) continue;
    // Joint for joint; the grippers are both normalised by their calibrations (0 closed .. 1
    // open), so copying the normalised value is ALOHA's leader -> follower gripper mapping.
    out.q[f] = in.arms[l].position;
    out.valid[f] = true;
  }
}

void TeleopController::drive_head(const TickInput& in, Command& out, bool fresh) noexcept {
  const int av = arms_.av;
  const bool tracked = (newest_.tracked & kHeadTracked) != 0;
  // Shared control: the head takes the camera while the operator holds any grip.
  const bool clutch = (params_.head_clutch == HeadClutch::kAlways && !params_.shared) ||
                      std::max(newest_.grip[0], newest_.grip[1]) > params_.grip_on;
  const bool engaged = params_.head && fresh && tracked && clutch && recording();
  status_.head_engaged = engaged;
  if (params_.shared && engaged && !head_was_engaged_) ++status_.head_takeovers;
  if (!engaged && params_.shared) {
    // Another controller has the camera now: the next takeover anchors on what it holds then.
    head_was_engaged_ = head_catching_up_ = false;
    head_goal_.reset();
    return;
  }
  if (!engaged) {
    // The arm holds its last target. A gap in the input alone (stale, the clutch still held)
    // keeps the anchor: when poses come again the camera goes back to where the head points, at
    // most head_catchup_rad_s / _m_s fast (a gap longer than stop_ms stops the episode).
    // Re-anchoring there would leave the camera turned away from the head by what the head
    // turned during the gap, and every Wi-Fi hiccup would add to it. A released clutch or lost
    // tracking re-anchors on engaging again.
    if (fresh || !(params_.head && tracked && clutch && recording())) {
      head_was_engaged_ = head_catching_up_ = false;
    } else if (head_was_engaged_ && !head_catching_up_) {
      head_catching_up_ = true;  // from the first pose after the gap
      ++status_.head_catchups;
    }
    return;
  }
  const kin::Pose head = to_robot(newest_.head);
  const kin::Pose measured = fk_av(joints_of(in.arms[av]));
  // Anchored on the goal the arm holds: the last target sent (the IK stage's integral action
  // already holds it there against the sag), or at the first engagement the commanded pose (as
  // the original; the measured one sags, and anchoring there drops the arm by its sag).
  const bool engaging = !head_was_engaged_;
  if (!head_was_engaged_ || reanchor_all_) {
    anchor(head_anchor_, head, head_goal_ ? *head_goal_ : commanded(in, av), true);
    head_catching_up_ = false;  // anchored afresh: nothing to catch up
  }
  head_was_engaged_ = true;
  const kin::Pose mapped = map(head_anchor_, head);
  kin::Pose target = mapped;
  if (head_catching_up_ && head_goal_) {
    const double dt = last_now_ns_ >= 0 ? static_cast<double>(in.now_ns - last_now_ns_) * 1e-9 : 0;
    const kin::Pose stepped = step_toward(*head_goal_, target, params_.head_catchup_rad_s * dt,
                                          params_.head_catchup_m_s * dt);
    head_catching_up_ =
        (stepped.pos - target.pos).norm() > 1e-9 || angle_between(stepped.rot, target.rot) > 1e-9;
    target = stepped;
  }
  target = slew(head_goal_, target, in.now_ns);
  // Out of sync against where the head points, so a catch-up shows as such.
  status_.head_error_m = (mapped.pos - measured.pos).norm();
  status_.head_error_rad = angle_between(mapped.rot, measured.rot);
  status_.head_out_of_sync =
      status_.head_error_m > params_.head_sync_m || status_.head_error_rad > params_.head_sync_rad;
  head_goal_ = target;
  if (hold_joints(2, av, in, target, head_anchor_.robot, engaging, out)) return;
  out.cartesian[av] = pose_target(target, -1);
}

kin::Pose TeleopController::slew(const std::optional<kin::Pose>& from, const kin::Pose& to,
                                 std::int64_t now_ns) const noexcept {
  if (!from || last_now_ns_ < 0 || now_ns <= last_now_ns_) return to;
  const double dt = static_cast<double>(now_ns - last_now_ns_) * 1e-9;
  return step_toward(*from, to, params_.target_max_rad_s * dt, params_.target_max_m_s * dt);
}

void TeleopController::drive_leaders_shared(const TickInput& in, Command& out) noexcept {
  for (int s = 0; s < 2; ++s) {
    const auto k = static_cast<std::size_t>(s);
    const int f = arms_.follower[k], l = arms_.leader[k];
    if (f < 0 || l < 0) continue;
    const hal::JointState& ls = in.arms[static_cast<std::size_t>(l)];
    const hal::JointState& fs = in.arms[static_cast<std::size_t>(f)];
    const int g = ls.count - 1;  // the gripper, after the chain's joints
    const bool closed = ls.position[static_cast<std::size_t>(g)] < params_.leader_closed;
    const bool squeeze = closed && !leader_closed_[k];
    leader_closed_[k] = closed;
    // How far the leader is from its follower, joint by joint (the grippers are caught instead).
    double offset = 0;
    int joint = -1;
    for (int j = 0; j < g; ++j) {
      const double d = std::abs(ls.position[static_cast<std::size_t>(j)] -
                                fs.position[static_cast<std::size_t>(j)]);
      if (d > offset) {
        offset = d;
        joint = j;
      }
    }
    status_.leader_offset_rad[k] = offset;
    status_.leader_offset_joint[k] = joint;
    const bool take = squeeze || (tick_requests_ & (s ? kRequestTakeRight : kRequestTakeLeft));
    const bool give = (tick_requests_ & (s ? kRequestGiveRight : kRequestGiveLeft)) != 0;
    LeaderHold& hold = leader_hold_[k];
    bool engaging = false;
    if (give && hold != LeaderHold::kDriver) {
      if (hold == LeaderHold::kOperator) ++status_.handbacks[k];
      hold = LeaderHold::kDriver;
    } else if (take && hold == LeaderHold::kDriver) {
      hold = LeaderHold::kPending;
    }
    if (hold == LeaderHold::kPending && offset < params_.hand_sync_rad) {
      // With its follower on every joint: the copy starts here, and moves it by less than the
      // sync bound (the start gesture's rule), braked by the safety envelope.
      hold = LeaderHold::kOperator;
      ++status_.takeovers[k];
      engaging = true;
    }
    status_.hand_pending[k] = hold == LeaderHold::kPending;
    status_.hand_out_of_sync[k] = hold == LeaderHold::kPending;
    // Pending, the operator has the arm already: it holds where the driver left it (no target),
    // so the leader can be brought to it.
    status_.hand_engaged[k] = hold != LeaderHold::kDriver;
    if (hold != LeaderHold::kOperator) continue;
    out.q[static_cast<std::size_t>(f)] = ls.position;
    out.valid[static_cast<std::size_t>(f)] = true;
    out.q[static_cast<std::size_t>(f)][static_cast<std::size_t>(g)] =
        caught_gripper(s, ls.position[static_cast<std::size_t>(g)], in, f, engaging);
  }
}

void TeleopController::drive_hands(const TickInput& in, Command& out, bool fresh) noexcept {
  if (params_.hands == Hands::kLeaders) {
    if (params_.shared)
      drive_leaders_shared(in, out);
    else if (recording())
      copy_leaders(in, out);
    return;
  }
  if (params_.hands != Hands::kControllers) return;
  for (int s = 0; s < 2; ++s) {
    const int f = arms_.follower[s];
    if (f < 0) continue;
    const bool tracked = (newest_.tracked & (s == 0 ? kLeftTracked : kRightTracked)) != 0;
    const bool engaged = fresh && tracked && newest_.grip[s] > params_.grip_on && recording();
    status_.hand_engaged[s] = engaged;
    if (params_.shared && engaged != hand_was_engaged_[s])
      ++(engaged ? status_.takeovers : status_.handbacks)[static_cast<std::size_t>(s)];
    if (!engaged) {
      hand_was_engaged_[s] = false;
      // Shared: another controller drives it now; a takeover anchors on what it holds then.
      if (params_.shared) hand_goal_[s].reset();
      continue;
    }
    const bool engaging = !hand_was_engaged_[s];
    const kin::Pose hand = to_robot(s == 0 ? newest_.left : newest_.right) * grip_to_site(s);
    const kin::Pose measured = fk_hand(s, joints_of(in.arms[f]));
    // Relative to engagement, through the head's heading: moving the hand toward where the
    // operator looks moves the gripper toward where the camera looks.
    if (!hand_was_engaged_[s] || reanchor_all_) {
      anchor(hand_anchor_[s], hand, hand_goal_[s] ? *hand_goal_[s] : commanded(in, f), false);
      if (head_anchor_.set) hand_anchor_[s].yaw = head_anchor_.yaw;
    }
    hand_was_engaged_[s] = true;
    const kin::Pose target = slew(hand_goal_[s], map(hand_anchor_[s], hand), in.now_ns);
    hand_goal_[s] = target;
    status_.hand_out_of_sync[s] = (target.pos - measured.pos).norm() > params_.hand_sync_m ||
                                  angle_between(target.rot, measured.rot) > params_.hand_sync_rad;
    // Trigger pulled = closed (the original's mapping).
    const double gripper = gripper_command(s, in, f, engaging);
    if (hold_joints(s, f, in, target, hand_anchor_[s].robot, engaging, out)) {
      out.q[static_cast<std::size_t>(f)][static_cast<std::size_t>(in.arms[f].count - 1)] = gripper;
      continue;
    }
    out.cartesian[f] = pose_target(target, gripper);
  }
}

bool TeleopController::hold_joints(int slot, int arm, const TickInput& in, const kin::Pose& goal,
                                   const kin::Pose& anchor, bool engaging, Command& out) noexcept {
  const auto k = static_cast<std::size_t>(slot);
  const auto a = static_cast<std::size_t>(arm);
  if (!params_.shared || in.targets.size() <= a) return false;
  if (engaging) {
    held_q_[k] = in.targets[a];
    holding_joints_[k] = true;
  }
  // Past tracking noise (1 mm, 0.01 rad) the goal is the operator's: the IK stage from then on.
  if (holding_joints_[k] &&
      ((goal.pos - anchor.pos).norm() > 1e-3 || angle_between(goal.rot, anchor.rot) > 1e-2))
    holding_joints_[k] = false;
  if (!holding_joints_[k]) return false;
  out.q[a] = held_q_[k];
  out.valid[a] = true;
  return true;
}

double TeleopController::gripper_command(int side, const TickInput& in, int arm,
                                         bool engaging) noexcept {
  const double want = 1.0 - newest_.trigger[static_cast<std::size_t>(side)];
  if (!params_.shared) return want;
  return caught_gripper(side, want, in, arm, engaging);
}

double TeleopController::caught_gripper(int side, double want, const TickInput& in, int arm,
                                        bool engaging) noexcept {
  const auto s = static_cast<std::size_t>(side);
  if (engaging) {
    // What the arm holds now: its target's gripper joint (the joint after the chain's), or the
    // measured one where the loop gives no targets.
    const auto a = static_cast<std::size_t>(arm);
    const int g = in.arms[a].count - 1;
    grip_hold_[s] = in.targets.size() > a ? in.targets[a][static_cast<std::size_t>(g)]
                                          : in.arms[a].position[static_cast<std::size_t>(g)];
    grip_side_[s] = want > grip_hold_[s] ? 1 : -1;
    status_.grip_caught[s] = false;
  }
  // Caught once the trigger comes within grip_catch of the held opening or passes it.
  if (!status_.grip_caught[s])
    status_.grip_caught[s] = std::abs(want - grip_hold_[s]) <= params_.grip_catch ||
                             (want > grip_hold_[s] ? 1 : -1) != grip_side_[s];
  return status_.grip_caught[s] ? want : grip_hold_[s];
}

void TeleopController::update_phase(const TickInput& in, bool fresh) noexcept {
  const unsigned requests = requests_.exchange(0);
  tick_requests_ = requests;
  // Every press of the tick's messages, not only the newest's: a page faster than the loop
  // delivers several a tick, and a press in one that is released by the next is still a press.
  const std::uint32_t pressed = pressed_;
  pressed_ = 0;
  if (status_.phase == Phase::kWaiting) {
    // Ready: the head looks with the camera's tilt (so the mapping is the original's), and the
    // leaders are where their followers are (so the copy does not jump).
    bool ready = true;
    if (params_.head) {
      ready = fresh && (newest_.tracked & kHeadTracked);
      if (ready) {
        const Eigen::Matrix3d h = to_robot(newest_.head).rot;
        const Eigen::Matrix3d c = fk_av(joints_of(in.arms[arms_.av])).rot;
        const double tilt = angle_between(levelled(h).transpose() * h, levelled(c).transpose() * c);
        status_.head_error_rad = tilt;
        // Forward is each frame's x axis: its height is the pitch.
        status_.head_pitch_off_rad =
            std::asin(std::clamp(h(2, 0), -1.0, 1.0)) - std::asin(std::clamp(c(2, 0), -1.0, 1.0));
        status_.head_out_of_sync = tilt > params_.start_tilt_rad;
        ready = !status_.head_out_of_sync;
      }
    }
    bool closed = false;
    if (params_.hands == Hands::kLeaders) {
      closed = true;
      for (int s = 0; s < 2; ++s) {
        const int f = arms_.follower[s], l = arms_.leader[s];
        if (f < 0) continue;
        const hal::JointState& ls = in.arms[l];
        const hal::JointState& fs = in.arms[f];
        closed = closed && ls.position[ls.count - 1] < params_.leader_closed;
        bool in_sync = true;
        for (int j = 0; j + 1 < ls.count; ++j)
          in_sync = in_sync && std::abs(ls.position[j] - fs.position[j]) < params_.hand_sync_rad;
        status_.hand_out_of_sync[s] = !in_sync;
        ready = ready && in_sync;
      }
    }
    status_.start_ready = ready;
    // The leaders' gesture is a squeeze: closed now, open before (grippers held shut when the
    // session begins do not start it).
    const bool squeeze = closed && !leaders_were_closed_;
    leaders_were_closed_ = closed;
    const bool asked = (requests & kRequestStart) || (pressed & kButtonA) || squeeze;
    if (asked && !ready) ++status_.starts_refused;
    if (asked && ready) {
      status_.phase = Phase::kRecording;
      first_tick_ = in.tick;
      recording_since_ns_ = in.now_ns - zero_ns_;
      reanchor_all_ = true;
    }
    return;
  }
  if (status_.phase != Phase::kRecording) return;
  if ((requests & kRequestDiscard) || (pressed & kButtonY))
    status_.phase = Phase::kDiscarded;
  else if ((requests & kRequestStop) || (pressed & kButtonB) ||
           (params_.max_episode_ticks > 0 && status_.episode_ticks >= params_.max_episode_ticks))
    status_.phase = Phase::kSaved;
  else if (uses_input() && !params_.shared) {
    // Quiet since the last message, or since the episode began if none came.
    const double quiet_ms =
        have_input_ ? status_.age_ms
                    : static_cast<double>(in.now_ns - zero_ns_ - recording_since_ns_) / 1e6;
    if (quiet_ms > params_.stop_ms) status_.phase = Phase::kLost;
  } else if (uses_input() && source_.live() && have_input_ &&
             (status_.age_ms > params_.stop_ms || source_.ended())) {
    // Shared control: the driver goes on without messages (a recorded operator, one not
    // connected yet), but not once a live operator's input has gone quiet or gone (the headset
    // page closed, the network lost): nobody could take over, so the robot stops safe. Either
    // clock may tell first: the loop's (simulated, in lockstep) or the source's own.
    status_.phase = Phase::kLost;
  }
}

bool TeleopController::decide(const TickInput& in, Command& out) noexcept {
  if (in.tick == 0) zero_ns_ = in.now_ns;
  status_.tick = in.tick;
  new_input_ = false;
  take_messages(in);
  const bool fresh = have_input_ && !status_.stale;
  if (status_.stale && recording()) ++status_.stale_ticks;
  update_phase(in, fresh);
  if (recording()) ++status_.episode_ticks;
  status_.head_engaged = false;
  status_.hand_engaged = {};
  if (recording()) {
    if (arms_.av >= 0) drive_head(in, out, fresh);
    drive_hands(in, out, fresh);
  } else {
    head_was_engaged_ = head_catching_up_ = false;
    hand_was_engaged_ = {};
  }
  reanchor_all_ = false;
  last_now_ns_ = in.now_ns;
  // A command that answers a message taken this tick: the loop times it from its arrival.
  if (new_input_ && recording()) out.input_ns = zero_ns_ + newest_arrive_ns_;
  if (published_mutex_.try_lock()) {
    published_ = status_;
    published_mutex_.unlock();
    published_cv_.notify_all();  // bounded: no waiter, no system call
  }
  // Everything not driven holds: valid stays false and no Cartesian target, so the loop keeps
  // each arm's last target (the deadman, the stale input, the waiting phase).
  return true;
}

bool TeleopController::finished() const noexcept {
  // A trace that ended before its start gesture will never start one.
  if (params_.shared)
    return status_.phase == Phase::kSaved || status_.phase == Phase::kDiscarded ||
           status_.phase == Phase::kLost;
  return status_.phase == Phase::kSaved || status_.phase == Phase::kDiscarded ||
         status_.phase == Phase::kLost ||
         (status_.phase == Phase::kWaiting && uses_input() && source_.ended());
}

}  // namespace avaloha::host::teleop
