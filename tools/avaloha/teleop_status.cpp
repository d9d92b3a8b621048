// The operator's status as `avaloha teleop` prints it: a line when what the operator needs to
// know changes, or (--status) a JSON line.
#include "teleop_status.hpp"

#include <chrono>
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
  return line;
}

}  // namespace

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
                            (s.head_out_of_sync ? "o" : "") + std::to_string(stage);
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
