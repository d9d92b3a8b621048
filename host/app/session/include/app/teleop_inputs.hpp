// Teleoperation in sessions: input traces and recorded input streams read from files, the teleop
// controller's arms and parameters from a run config, and the status a front end shows.
#pragma once

#include <string>
#include <vector>

#include "app/run_config.hpp"
#include "host/teleop.hpp"

namespace avaloha::app {

// A trace file: CSV, '#' lines skipped, one message a row: arrive_ms (loop time it arrives at,
// from the run's start), then the message's 30 columns (host::teleop::message_columns()).
// Throws ConfigError naming path:line.
std::vector<host::teleop::TimedMessage> read_teleop_trace(const std::string& path);
void write_teleop_trace(const std::string& path,
                        const std::vector<host::teleop::TimedMessage>& messages);
// The input stream a teleop episode recorded (/teleop/messages), as a trace that replays it.
std::vector<host::teleop::TimedMessage> read_teleop_inputs(const std::string& episode);

// The episode's input log: one row a message as the controller took it.
inline constexpr int kLogWidth = 3 + host::teleop::kMessageWidth;  // tick, arrive_ns, rejection
std::vector<std::string> teleop_log_columns();
std::vector<double> teleop_log_values(const std::vector<host::teleop::LoggedMessage>& log);

host::teleop::TeleopArms teleop_arms(const std::vector<std::string>& arm_names);
host::teleop::TeleopParams teleop_params(const TeleopConfig& config, double period_s);

// The status a front end shows, as JSON (phase, engaged, out of sync, stale, counters).
nlohmann::json teleop_status_json(const host::teleop::Status& s);
// A follower's joint by its index in the chain (waist .. wrist_rotate); "" past them.
const char* arm_joint_name(int joint) noexcept;

}  // namespace avaloha::app
