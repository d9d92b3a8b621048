// Teleoperation's pieces a session assembles: traces and recorded inputs read from files, the
// episode's input log, the controller's arms and parameters, and its status as JSON.
#include "app/teleop_inputs.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>

#include "host/episode_reader.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::app {

namespace tp = host::teleop;

std::vector<tp::TimedMessage> read_teleop_trace(const std::string& path) {
  const auto rows = read_number_rows(path, 1 + tp::kMessageWidth, true);
  std::vector<tp::TimedMessage> out;
  out.reserve(rows.size());
  std::int64_t last = 0;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    tp::TimedMessage m;
    const std::string at = path + " message " + std::to_string(i + 1);
    if (!std::isfinite(rows[i][0]) || rows[i][0] < 0 || rows[i][0] > 1e12 ||
        (m.arrive_ns = std::llround(rows[i][0] * 1e6)) < last)
      throw ConfigError(at +
                        ": arrive_ms must be a time from the run's start that does not go back");
    last = m.arrive_ns;
    if (!tp::from_row(std::span<const double>(rows[i]).subspan(1), m.message))
      throw ConfigError(at +
                        ": seq, tracked and buttons must be whole numbers >= 0 (tracked 0..7)");
    out.push_back(m);
  }
  return out;
}

void write_teleop_trace(const std::string& path, const std::vector<tp::TimedMessage>& messages) {
  std::ofstream f(path);
  f.precision(17);
  f << "# arrive_ms";
  const char* const* cols = tp::message_columns();
  for (int k = 0; k < tp::kMessageWidth; ++k)
    f << "," << cols[k];
  f << "\n";
  std::array<double, tp::kMessageWidth> row{};
  for (const auto& m : messages) {
    tp::to_row(m.message, row);
    f << static_cast<double>(m.arrive_ns) / 1e6;
    for (double v : row)
      f << "," << v;
    f << "\n";
  }
  f.close();
  if (!f) throw ConfigError("cannot write " + path);
}

std::vector<std::string> teleop_log_columns() {
  std::vector<std::string> c = {"tick", "arrive_ns", "rejection"};
  const char* const* cols = tp::message_columns();
  for (int k = 0; k < tp::kMessageWidth; ++k)
    c.emplace_back(cols[k]);
  return c;
}

std::vector<double> teleop_log_values(const std::vector<tp::LoggedMessage>& log) {
  std::vector<double> v(log.size() * kLogWidth);
  for (std::size_t i = 0; i < log.size(); ++i) {
    double* row = v.data() + i * kLogWidth;
    row[0] = static_cast<double>(log[i].tick);
    row[1] = static_cast<double>(log[i].arrive_ns);  // exact below 2^53 ns (104 days)
    row[2] = static_cast<double>(log[i].rejection);
    tp::to_row(log[i].message, std::span<double>(row + 3, tp::kMessageWidth));
  }
  return v;
}

std::vector<tp::TimedMessage> read_teleop_inputs(const std::string& episode) {
  std::int64_t rows = 0;
  int cols = 0;
  std::vector<double> v;
  try {
    const host::EpisodeReader r(episode);
    v = r.matrix("teleop/messages", rows, cols);
  } catch (const std::runtime_error& e) {
    throw ConfigError(std::string(e.what()) + " (inputs_from needs an episode recorded by teleop)");
  }
  if (cols != kLogWidth)
    throw ConfigError(episode + ": /teleop/messages has " + std::to_string(cols) +
                      " columns, expected " + std::to_string(kLogWidth));
  std::vector<tp::TimedMessage> out;
  for (std::int64_t i = 0; i < rows; ++i) {
    const double* row = v.data() + i * kLogWidth;
    tp::TimedMessage m;
    m.arrive_ns = static_cast<std::int64_t>(row[1]);
    if (!tp::from_row(std::span<const double>(row + 3, tp::kMessageWidth), m.message) ||
        (!out.empty() && m.arrive_ns < out.back().arrive_ns))
      throw ConfigError(episode + ": /teleop/messages row " + std::to_string(i) + " is damaged");
    out.push_back(m);  // rejected ones too: the replay must turn them away again
  }
  return out;
}

tp::TeleopArms teleop_arms(const std::vector<std::string>& names) {
  tp::TeleopArms a;
  namespace pr = protocol;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const int k = static_cast<int>(i);
    const auto* d = pr::find_arm(names[i]);
    if (d == nullptr || d->name != names[i]) continue;  // only an arm's own name, as the loop's
    const int side = d->side == pr::Side::kLeft ? 0 : d->side == pr::Side::kRight ? 1 : -1;
    if (d->role == pr::ArmRole::kActiveVision) a.av = k;
    if (d->role == pr::ArmRole::kFollower && side >= 0) a.follower[side] = k;
    if (d->role == pr::ArmRole::kLeader && side >= 0) a.leader[side] = k;
  }
  return a;
}

tp::TeleopParams teleop_params(const TeleopConfig& c, double period_s) {
  tp::TeleopParams p;
  p.hands = c.hands;
  p.head = c.head;
  p.head_clutch = c.head_clutch;
  p.stale_ms = c.stale_ms;
  p.stop_ms = c.stop_ms;
  p.head_catchup_rad_s = c.head_catchup_rad_s;
  p.head_catchup_m_s = c.head_catchup_m_s;
  p.max_episode_ticks = c.episode_s > 0 ? std::llround(c.episode_s / period_s) : 0;
  return p;
}

const char* arm_joint_name(int joint) noexcept {
  static constexpr const char* kNames[] = {"waist",        "shoulder",    "elbow",
                                           "forearm_roll", "wrist_angle", "wrist_rotate"};
  return joint >= 0 && joint < 6 ? kNames[joint] : "";
}

nlohmann::json teleop_status_json(const tp::Status& s) {
  nlohmann::json j = {{"phase", tp::phase_name(s.phase)},
                      {"tick", s.tick},
                      {"episode_ticks", s.episode_ticks},
                      {"input", s.input},
                      {"stale", s.stale},
                      {"age_ms", s.age_ms},
                      {"head_engaged", s.head_engaged},
                      {"hands_engaged", {s.hand_engaged[0], s.hand_engaged[1]}},
                      {"head_out_of_sync", s.head_out_of_sync},
                      {"hands_out_of_sync", {s.hand_out_of_sync[0], s.hand_out_of_sync[1]}},
                      {"start_ready", s.start_ready},
                      {"head_error_m", s.head_error_m},
                      {"head_error_rad", s.head_error_rad},
                      {"head_pitch_off_rad", s.head_pitch_off_rad},
                      {"accepted", s.gate.accepted},
                      {"rejected",
                       {{"non_finite", s.gate.non_finite},
                        {"out_of_order", s.gate.out_of_order},
                        {"jump", s.gate.jumps},
                        {"out_of_range", s.gate.out_of_range}}},
                      {"stale_ticks", s.stale_ticks},
                      {"reanchors", s.reanchors},
                      {"head_catchups", s.head_catchups},
                      {"starts_refused", s.starts_refused}};
  // Shared control: who commands each arm now (the page and LCM show it), and the counts.
  if (s.shared) {
    const auto who = [](bool op) { return op ? "operator" : "policy"; };
    const auto hand = [&](int k) {
      return s.hand_pending[static_cast<std::size_t>(k)]
                 ? "pending"
                 : who(s.hand_engaged[static_cast<std::size_t>(k)]);
    };
    // With the leader arms: how far each leader is from its follower, and on which joint.
    const auto joint = [&](int k) {
      const char* name = arm_joint_name(s.leader_offset_joint[static_cast<std::size_t>(k)]);
      return *name ? nlohmann::json(name) : nlohmann::json(nullptr);
    };
    j["shared"] = {{"left", hand(0)},
                   {"right", hand(1)},
                   {"av", who(s.head_engaged)},
                   {"leader_offset_rad", {s.leader_offset_rad[0], s.leader_offset_rad[1]}},
                   {"leader_offset_joint", {joint(0), joint(1)}},
                   {"takeovers", {s.takeovers[0], s.takeovers[1]}},
                   {"handbacks", {s.handbacks[0], s.handbacks[1]}},
                   {"head_takeovers", s.head_takeovers},
                   {"grip_caught", {s.grip_caught[0], s.grip_caught[1]}}};
  }
  return j;
}

}  // namespace avaloha::app
