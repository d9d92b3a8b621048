// The operator's status as `avaloha teleop` prints it: a line when what the operator needs to
// know changes, or (--status) a JSON line.
#include "teleop_status.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include "app/teleop_inputs.hpp"
#include "app/teleop_sessions.hpp"

namespace avaloha::cli {

namespace tp = host::teleop;

namespace {

std::string status_line(const tp::Status& s) {
  // Recording: the loop tick the episode's first row is (the line comes up to 100 ms later).
  std::string line =
      s.phase == tp::Phase::kRecording
          ? std::string("recording from loop tick ") +
                std::to_string(s.tick - s.episode_ticks + 1) + " (the episode's tick 0)"
          : std::string(tp::phase_name(s.phase)) + " at tick " + std::to_string(s.tick);
  if (s.phase == tp::Phase::kWaiting)
    line += s.start_ready ? " (ready: give the start gesture)"
            : s.input     ? " (head out of line with the camera, or leaders out of sync)"
                          : " (no input yet)";
  if (s.stale && s.input) line += ", input stale";
  if (s.head_out_of_sync) line += ", head out of sync";
  if (s.shared) {
    // Shared control: who commands the arms now.
    const auto who = [](bool op) { return op ? "operator" : "policy"; };
    const auto hand = [&](int k) {
      if (!s.hand_pending[k]) return std::string(who(s.hand_engaged[k]));
      char b[96];  // a leader takeover waits for the leader to be with its follower
      std::snprintf(b, sizeof b, "pending (bring the leader to it: %.2f rad off at the %s)",
                    s.leader_offset_rad[k], app::arm_joint_name(s.leader_offset_joint[k]));
      return std::string(b);
    };
    line += std::string("; left: ") + hand(0) + ", right: " + hand(1) +
            ", camera: " + who(s.head_engaged);
    for (int k = 0; k < 2; ++k)
      if (s.hand_engaged[k] && !s.grip_caught[k])
        line += std::string(", ") + (k == 0 ? "left" : "right") +
                " gripper held until the trigger reaches it";
  }
  return line;
}

// Shared control: who commands each arm, and the grippers caught (a change prints a line).
std::string who_key(const tp::Status& s) {
  std::string k;
  for (const bool b : {s.head_engaged, s.hand_engaged[0], s.hand_engaged[1], s.grip_caught[0],
                       s.grip_caught[1], s.hand_pending[0], s.hand_pending[1]})
    k += b ? '1' : '0';
  // A leader takeover that waits: a line each 0.05 rad the leader comes closer (or goes away),
  // so that an operator without the headset page sees the offset shrink.
  for (int side = 0; side < 2; ++side)
    if (s.hand_pending[static_cast<std::size_t>(side)])
      k += "/" +
           std::to_string(std::lround(s.leader_offset_rad[static_cast<std::size_t>(side)] / 0.05));
  return k;
}

}  // namespace

int write_demo_trace(const std::string& file, const std::string& task, std::uint64_t seed,
                     int episodes, bool at_zero) {
  if (!task.empty()) {
    const auto messages = app::demonstrator_traces(task, seed, episodes);
    app::write_teleop_trace(file, messages);
    const std::string cfg = std::filesystem::path(file).replace_extension(".json").string();
    app::RunConfig c = app::demonstrator_teleop_config(task, seed, file);
    c.record.episode = "out/teleop/" + task + "_{n}.hdf5";
    c.out = "out/teleop";
    std::ofstream(cfg) << c.to_json().dump(2) << "\n";
    std::cout << "avaloha teleop: wrote " << messages.size() << " messages of the " << task
              << " demonstrator (seed " << seed << ") to " << file
              << "; play them with avaloha teleop --config " << cfg << "\n";
    return 0;
  }
  const auto messages = app::demo_head_trace(12.0, 72.0, at_zero);
  app::write_teleop_trace(file, messages);
  std::cout << "avaloha teleop: wrote " << messages.size() << " messages (12 s at 72 Hz) to "
            << file << "\n";
  return 0;
}

StatusPrinter::StatusPrinter(tp::TeleopController& c, const app::Session& s, int episode,
                             bool json_lines)
    : c_(c), s_(s), episode_(episode), json_(json_lines) {
  thread_ = std::thread([this] { run(); });
}

StatusPrinter::~StatusPrinter() {
  {
    std::lock_guard<std::mutex> lock(m_);
    done_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void StatusPrinter::run() {
  std::string last;
  std::unique_lock<std::mutex> lock(m_);
  while (!cv_.wait_for(lock, std::chrono::milliseconds(100), [this] { return done_; })) {
    const tp::Status s = c_.latest_status();
    const int stage = s_.latest_stage();
    std::string line = status_line(s);
    if (stage >= 0) line += ", stage " + std::to_string(stage);
    // What the operator needs to know changed (not the tick count).
    const std::string key = std::string(tp::phase_name(s.phase)) + (s.start_ready ? "r" : "") +
                            (s.input ? "i" : "") + (s.stale ? "s" : "") +
                            (s.head_out_of_sync ? "o" : "") + std::to_string(stage) +
                            (s.shared ? who_key(s) : "");
    if (key == last) continue;
    last = key;
    if (json_) {
      auto j = app::teleop_status_json(s);
      j["stage"] = stage;
      j["episode"] = episode_;
      std::cout << j.dump() << "\n" << std::flush;
    } else {
      std::cout << "avaloha teleop: " << (episode_ > 0 ? "[" + std::to_string(episode_) + "] " : "")
                << line << "\n"
                << std::flush;
    }
  }
}

}  // namespace avaloha::cli
