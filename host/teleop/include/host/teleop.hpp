// Teleoperation: the operator's input as a stream of messages (head, two controllers, triggers,
// grips, buttons) in one written-down convention, the gate that rejects bad messages, and the
// controller that turns input and leader arms into the loop's commands (gestures, clutch,
// deadman, pose-age watchdog, out-of-sync state). Sees hal/ interfaces and avaloha::kin only.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "host/kin/chain.hpp"
#include "host/loop.hpp"
#include "host/teleop_modes.hpp"

namespace avaloha::host::teleop {

// Coordinates, written down once:
//  - A message carries poses as WebXR gives them: right-handed, metres, +x right, +y up, -z
//    forward (the headset's own world, origin where tracking started); orientations as unit
//    quaternions in WebXR's order (x, y, z, w). Head = the viewer pose; hands = the grip poses.
//  - The robot's world is z-up (sim/models: the operator stands at -y looking toward +y).
//  - to_robot() changes basis with G = [[0,0,-1],[-1,0,0],[0,1,0]] (WebXR -z -> +x forward,
//    +x -> -y, +y -> +z): p' = G p, R' = G R G^T. A head looking straight ahead then has body
//    axes x forward, y left, z up: the convention of the AV camera's frame (zed_camera_center).
//    Only relative motion is used, so the yaw between the headset's world and the robot's does
//    not matter; gravity (z) does, for levelling.
struct XrPose {
  std::array<double, 3> position{};
  std::array<double, 4> orientation{0, 0, 0, 1};  // x, y, z, w
};
kin::Pose to_robot(const XrPose& p) noexcept;
XrPose from_robot(const kin::Pose& p) noexcept;
// A controller's grip frame (x forward, y left, z up once in the robot's basis) to its arm's
// gripper_control site: a quarter turn about z (side 0 left: +90 deg, 1 right: -90 deg), since
// the left gripper points along its site's -y and the right along +y.
kin::Pose grip_to_site(int side) noexcept;
// The frame a chain's IK drives (the ZED centre, gripper_control) at joints q (>= dof values).
kin::Pose end_effector(const kin::Chain& chain, std::span<const double> q) noexcept;

// Buttons as a bit set; the WebXR gamepad's A/B (right) and X/Y (left).
inline constexpr std::uint32_t kButtonA = 1u << 0;  // start an episode (where no leaders)
inline constexpr std::uint32_t kButtonB = 1u << 1;  // stop and save
inline constexpr std::uint32_t kButtonX = 1u << 2;
inline constexpr std::uint32_t kButtonY = 1u << 3;  // stop and discard (redo)

inline constexpr std::uint8_t kHeadTracked = 1u << 0;
inline constexpr std::uint8_t kLeftTracked = 1u << 1;
inline constexpr std::uint8_t kRightTracked = 1u << 2;

// One message as a source delivers it.
struct Message {
  std::int64_t seq = 0;  // strictly increasing per source
  double stamp_ms = 0;   // the source's clock (performance.now()); must not go back
  XrPose head, left, right;
  std::uint8_t tracked = 0;                 // kHeadTracked | kLeftTracked | kRightTracked
  std::array<double, 2> trigger{}, grip{};  // left, right; 0..1
  std::uint32_t buttons = 0;
};
// A message as a row of numbers (trace files, the episode's input datasets): seq, stamp_ms,
// head p xyz q xyzw, left (7), right (7), tracked, trigger l r, grip l r, buttons.
inline constexpr int kMessageWidth = 30;
void to_row(const Message& m, std::span<double> row) noexcept;
// false when the row is not a message (width, flags or buttons that are not whole numbers).
bool from_row(std::span<const double> row, Message& m) noexcept;
const char* const* message_columns() noexcept;  // kMessageWidth names

// Where messages come from. poll() hands over, oldest first, every message that has arrived by
// `now_ns` (the loop's clock, from the run's first tick), with the time it arrived; false when
// there is none. Bounded, no allocation.
class Source {
 public:
  virtual ~Source() = default;
  virtual bool poll(std::int64_t now_ns, Message& out, std::int64_t& arrived_ns) noexcept = 0;
  // True when no message will come any more (a trace played to its end; a live source never).
  virtual bool ended() const noexcept { return false; }
  // An operator is behind it as it runs (the headset page), not a recording: in shared control
  // its silence or its end means nobody can take over any more.
  virtual bool live() const noexcept { return false; }
};

// A recorded trace: each message with the loop time it arrives at (ns from the loop's start).
// On the simulated clock it replays a session bit for bit.
struct TimedMessage {
  std::int64_t arrive_ns = 0;
  Message message;
};
class TraceSource final : public Source {
 public:
  explicit TraceSource(std::vector<TimedMessage> messages);
  bool poll(std::int64_t now_ns, Message& out, std::int64_t& arrived_ns) noexcept override;
  bool ended() const noexcept override { return next_ >= messages_.size(); }
  std::size_t size() const noexcept { return messages_.size(); }
  // The next run starts at trace time `from_ns` (a trace of several episodes, one a session):
  // arrivals are then given from there. next_arrival(): the next message's trace time, -1 at
  // the end.
  void rebase(std::int64_t from_ns) noexcept { base_ns_ = from_ns; }
  std::int64_t next_arrival() const noexcept { return ended() ? -1 : messages_[next_].arrive_ns; }

 private:
  std::vector<TimedMessage> messages_;
  std::size_t next_ = 0;
  std::int64_t base_ns_ = 0;
};

// Why a message was turned away (counted per reason; never reaches the IK).
enum class Rejection : std::uint8_t {
  kNone,
  kNonFinite,   // NaN / inf anywhere, or a quaternion that is not unit length
  kOutOfOrder,  // seq not above the last accepted one
  kJump,        // a pose moved further than a person can since the last accepted message arrived
  kRange,       // triggers / grips outside 0..1
};
const char* rejection_name(Rejection r) noexcept;

struct GateLimits {
  double max_speed = 4.0;           // m/s: a fast hand; a head moves slower
  double max_angular_speed = 20.0;  // rad/s
  // Messages that arrived closer than this (a burst after a gap) are judged over this interval.
  double min_interval_ms = 8.0;
  double slack_m = 0.01, slack_rad = 0.05;  // tracking noise allowed on top
};
struct GateCounters {
  std::int64_t accepted = 0, non_finite = 0, out_of_order = 0, jumps = 0, out_of_range = 0;
  std::int64_t rejected() const noexcept {
    return non_finite + out_of_order + jumps + out_of_range;
  }
};
class InputGate {
 public:
  explicit InputGate(const GateLimits& limits = {}) : limits_(limits) {}
  // Judges one message against the last accepted one; accepted messages become the reference.
  // Speed is measured between the times the host received them (`arrived_ns`, the loop's clock),
  // never the sender's stamps: a page whose clock jumps, a burst after a gap or an old message
  // sent again cannot make a large move look slow. stamp_ms is kept for latency figures only.
  Rejection check(const Message& m, std::int64_t arrived_ns) noexcept;
  const GateCounters& counters() const noexcept { return counters_; }
  // True for the first accepted message after a rejected jump (the mapping re-anchors then).
  bool discontinuity() const noexcept { return discontinuity_; }

 private:
  GateLimits limits_;
  GateCounters counters_;
  std::optional<Message> last_;
  std::int64_t last_arrived_ns_ = 0;
  bool jumped_ = false, discontinuity_ = false;
};

// The loop arms the controller drives (loop indices; -1: absent).
struct TeleopArms {
  int av = -1;                          // the AV arm (middle): the head drives it
  std::array<int, 2> follower{-1, -1};  // left, right manipulators
  std::array<int, 2> leader{-1, -1};    // leader_left, leader_right (read only)
};

struct TeleopParams {
  Hands hands = Hands::kControllers;
  HeadClutch head_clutch = HeadClutch::kAlways;
  bool head = true;      // the head drives the AV arm (false: it holds)
  double grip_on = 0.5;  // a grip above this is held (a clutch engaged)
  // Pose-age watchdog: no accepted message for stale_ms -> hold; for stop_ms (once an episode
  // runs) -> a safe stop.
  double stale_ms = 200, stop_ms = 1500;
  // Start: both leader grippers within 10 % of closed (Hands::kLeaders), or button A, with the
  // head's tilt within start_tilt_rad of the camera's. Out of sync while running: the measured
  // camera (hand) further than the given bounds from its target.
  double leader_closed = 0.1, start_tilt_rad = 0.2;
  double head_sync_m = 0.05, head_sync_rad = 0.3;
  // After a gap in the input (stale, the clutch held) the camera goes back to where the head
  // points at most this fast, then follows directly again: no lurch, and no lasting offset.
  double head_catchup_rad_s = 0.5, head_catchup_m_s = 0.1;
  double hand_sync_m = 0.04, hand_sync_rad = 0.3;
  // The mapped targets (the camera's and each gripper's) move at most this fast, whatever the
  // input does: a hand faster than the arm is followed at this speed, not in a lunge. The loop's
  // joint envelope bounds the arm on top of it.
  double target_max_m_s = 1.0, target_max_rad_s = 3.14159;
  std::int64_t max_episode_ticks = 0;  // > 0: the episode ends (saved) after this many ticks
  // Shared control (host/shared_control.hpp): another controller drives, and the operator takes
  // over an arm while its grip is held (the head the AV arm while any grip is held) and hands
  // it back by letting go. The episode runs from the first tick (no start gesture); B saves, Y
  // discards; input that goes quiet hands back instead of stopping. Each takeover anchors on
  // what the arm holds then, the gripper included: it keeps the held opening until the trigger
  // comes to it (within grip_catch), so taking over never opens a closed hand.
  bool shared = false;
  double grip_catch = 0.05;
  GateLimits gate;
};

enum class Phase : std::uint8_t {
  kWaiting,    // for the start gesture: the robot holds
  kRecording,  // the episode runs
  kSaved,      // ended by the stop gesture, B or its length: keep it
  kDiscarded,  // ended by Y: throw it away
  kLost,       // the input went quiet past stop_ms: stopped safe (what ran is kept)
};
const char* phase_name(Phase p) noexcept;

// What any front end shows the operator, every tick.
struct Status {
  Phase phase = Phase::kWaiting;
  std::int64_t tick = 0, episode_ticks = 0;
  bool input = false;  // a message has been accepted
  bool stale = false;  // the newest is older than stale_ms
  double age_ms = 0;   // of the newest accepted message
  bool head_engaged = false;
  std::array<bool, 2> hand_engaged{};
  bool head_out_of_sync = false;
  std::array<bool, 2> hand_out_of_sync{};
  bool start_ready = false;  // the start gesture would be taken now (head level with the camera)
  std::int64_t starts_refused = 0;  // start gestures that came while it was not ready
  double head_error_m = 0, head_error_rad = 0;
  // Waiting for the start: the head's pitch less the camera's (> 0: the head looks higher, so
  // the operator tilts it down by this much to be level with the camera).
  double head_pitch_off_rad = 0;
  GateCounters gate;
  std::int64_t stale_ticks = 0, reanchors = 0;
  std::int64_t head_catchups = 0;  // gaps in the input the head's camera caught up after
  // Shared control: engaged means the operator commands that arm; takeovers and hand-backs
  // counted per hand (the AV arm's with the head); the grippers whose trigger has reached the
  // held opening.
  bool shared = false;
  std::array<std::int64_t, 2> takeovers{}, handbacks{};
  std::int64_t head_takeovers = 0;
  std::array<bool, 2> grip_caught{};
  // Shared control with the leader arms: a takeover asked (the leader's squeeze, or a key) waits,
  // the follower held where it is, until the leader is within hand_sync_rad of it on every joint;
  // meanwhile the largest offset and its joint (-1: none) say how far the operator has to go.
  std::array<bool, 2> hand_pending{};
  std::array<double, 2> leader_offset_rad{};
  std::array<int, 2> leader_offset_joint{-1, -1};
};

// One message as the controller took it: the loop tick and time it arrived, why it was turned
// away (kNone: accepted), the message. The session's input log, and a replay's trace.
struct LoggedMessage {
  std::int64_t tick = 0, arrive_ns = 0;
  Rejection rejection = Rejection::kNone;
  Message message;
};

class TeleopController final : public Controller {
 public:
  // `log_capacity`: messages kept for the episode (preallocated; later ones are counted only).
  TeleopController(const TeleopArms& arms, const TeleopParams& params, Source& source,
                   std::size_t log_capacity = 200000);
  const char* name() const noexcept override { return "teleop"; }
  void start(const TickInput& first) override;  // throws std::invalid_argument (arms, counts)
  bool decide(const TickInput& in, Command& out) noexcept override;
  bool finished() const noexcept override;

  // The loop thread's status (call from the loop's thread, or after run()).
  const Status& status() const noexcept { return status_; }
  // The newest status any thread may read: published every tick the reader is not copying it
  // (try_lock: the tick never waits for a front end).
  Status latest_status() const {
    std::lock_guard<std::mutex> lock(published_mutex_);
    return published_;
  }
  // Blocks (at most `bound`) until a published status satisfies `ok`; false on the bound. Each
  // tick that publishes wakes it: a front end or a test waits on the loop's own event.
  template <class Pred>
  bool wait_status(Pred ok, std::chrono::milliseconds bound) const {
    std::unique_lock<std::mutex> lock(published_mutex_);
    return published_cv_.wait_for(lock, bound, [&] { return ok(published_); });
  }
  bool recording() const noexcept { return status_.phase == Phase::kRecording; }
  // The loop tick of the episode's first recorded tick (-1: not started).
  std::int64_t first_recorded_tick() const noexcept { return first_tick_; }
  const std::vector<LoggedMessage>& log() const noexcept { return log_; }
  std::int64_t log_dropped() const noexcept { return log_dropped_; }
  // From any thread (a front end's key or pedal): start / stop-and-save / discard.
  void request_start() noexcept { requests_.fetch_or(kRequestStart); }
  void request_stop() noexcept { requests_.fetch_or(kRequestStop); }
  void request_discard() noexcept { requests_.fetch_or(kRequestDiscard); }
  // Shared control with the leader arms (a pedal, a key, the page): take side 0 (left) or 1
  // (right) from the driver, as the leader's squeeze does, or hand it back.
  void request_take(int side) noexcept {
    requests_.fetch_or(side ? kRequestTakeRight : kRequestTakeLeft);
  }
  void request_give(int side) noexcept {
    requests_.fetch_or(side ? kRequestGiveRight : kRequestGiveLeft);
  }

 private:
  static constexpr unsigned kRequestStart = 1, kRequestStop = 2, kRequestDiscard = 4,
                            kRequestTakeLeft = 8, kRequestTakeRight = 16, kRequestGiveLeft = 32,
                            kRequestGiveRight = 64;
  // An input pose mapped onto a robot frame relative to where both were at engagement.
  struct Anchor {
    bool set = false;
    kin::Pose input, robot;
    Eigen::Matrix3d yaw = Eigen::Matrix3d::Identity();  // levelled robot · levelled input^-1
  };
  void take_messages(const TickInput& in) noexcept;
  void anchor(Anchor& a, const kin::Pose& input, const kin::Pose& robot, bool level) noexcept;
  kin::Pose map(const Anchor& a, const kin::Pose& input) const noexcept;
  void copy_leaders(const TickInput& in, Command& out) noexcept;
  // `to`, or as far toward it from `from` as target_max_m_s / _rad_s allow since the last tick.
  kin::Pose slew(const std::optional<kin::Pose>& from, const kin::Pose& to,
                 std::int64_t now_ns) const noexcept;
  void drive_head(const TickInput& in, Command& out, bool fresh) noexcept;
  void drive_hands(const TickInput& in, Command& out, bool fresh) noexcept;
  void update_phase(const TickInput& in, bool fresh) noexcept;
  kin::Pose fk_av(std::span<const double> q) const noexcept { return end_effector(*av_chain_, q); }
  kin::Pose commanded(const TickInput& in, int arm) const noexcept;  // FK of the held target
  kin::Pose fk_hand(int side, std::span<const double> q) const noexcept {
    return end_effector(*hand_chains_[static_cast<std::size_t>(side)], q);
  }

  TeleopArms arms_;
  TeleopParams params_;
  Source& source_;
  InputGate gate_;
  std::optional<kin::Chain> av_chain_;
  std::array<std::optional<kin::Chain>, 2> hand_chains_;
  Message newest_{};
  bool have_input_ = false, new_input_ = false;
  std::int64_t newest_arrive_ns_ = 0;
  std::uint32_t last_buttons_ = 0;  // of the last accepted message
  std::uint32_t pressed_ = 0;       // buttons pressed in the messages taken since the last tick
  bool leaders_were_closed_ = false;
  // Shared control with the leaders: per side, whether the operator has the arm (or asked for
  // it and the leader is not with it yet), each leader gripper's last state (a squeeze is its
  // closing), and this tick's take / give requests.
  enum class LeaderHold : std::uint8_t { kDriver, kPending, kOperator };
  std::array<LeaderHold, 2> leader_hold_{};
  std::array<bool, 2> leader_closed_{};
  unsigned tick_requests_ = 0;
  void drive_leaders_shared(const TickInput& in, Command& out) noexcept;
  Anchor head_anchor_;
  std::optional<kin::Pose> head_goal_;  // the last target sent (where a re-engagement anchors)
  std::array<std::optional<kin::Pose>, 2> hand_goal_;
  std::array<Anchor, 2> hand_anchor_;
  bool head_was_engaged_ = false;
  bool head_catching_up_ = false;  // a gap held the head, anchor kept: the goal slews back
  std::int64_t last_now_ns_ = -1;  // the previous tick's time (the catch-up's step)
  std::array<bool, 2> hand_was_engaged_{};
  std::array<double, 2> grip_hold_{};  // shared: the opening the arm held at the takeover
  // Shared: the joints each taken arm held (hands, then the AV arm), commanded as they are until
  // the operator's mapped goal leaves the takeover pose: the IK stage's solution of that same
  // pose is a few mrad off the policy's joints, and a takeover must not move the arm.
  std::array<std::array<double, hal::kMaxArmJoints>, 3> held_q_{};
  std::array<bool, 3> holding_joints_{};
  bool hold_joints(int slot, int arm, const TickInput& in, const kin::Pose& goal,
                   const kin::Pose& anchor, bool engaging, Command& out) noexcept;
  std::array<int, 2> grip_side_{};  // shared: which side of it the trigger started on
  double gripper_command(int side, const TickInput& in, int arm, bool engaging) noexcept;
  // Shared: the arm's opening at the takeover until `want` comes within grip_catch of it.
  double caught_gripper(int side, double want, const TickInput& in, int arm,
                        bool engaging) noexcept;
  bool uses_input() const noexcept { return params_.head || params_.hands == Hands::kControllers; }
  bool reanchor_all_ = false;
  std::int64_t zero_ns_ = 0, recording_since_ns_ = 0;  // the loop's clock at tick 0; at start
  Status status_;
  std::int64_t first_tick_ = -1;
  std::vector<LoggedMessage> log_;
  std::int64_t log_dropped_ = 0;
  std::atomic<unsigned> requests_{0};
  mutable std::mutex published_mutex_;
  mutable std::condition_variable published_cv_;
  Status published_;
};

}  // namespace avaloha::host::teleop
