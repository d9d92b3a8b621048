// Teleoperation in sessions: input traces and recorded input streams read from files, the teleop
// controller's arms and parameters from a run config, and the status a front end shows.
#pragma once

#include <string>
#include <vector>

#include "app/run_config.hpp"
#include "host/teleop.hpp"

namespace avaloha::app {

// A head that looks around the table (no headset needed): level with the AV camera at its start
// pose, A at 0.3 s, turns left and right, nods, leans in, B at the end; `rate_hz` messages a
// second as a browser sends them. What `avaloha teleop --write-demo-trace` writes.
// `at_zero`: level with the camera with every AV joint at 0 instead (firmware-sim's servos
// without physics start there).
std::vector<host::teleop::TimedMessage> demo_head_trace(double seconds, double rate_hz,
                                                        bool at_zero = false);

// An operator recorded from a task's scripted demonstrator (a session on sim, seed `seed`): one
// message a tick with the head where the demonstrator's gaze puts the camera and the hands where
// it puts the grippers (grips held, trigger = 1 - gripper), each arriving one tick after the
// demonstrator gave it; the first message (at 0, button A) has the start pose, where the teleop
// mapping anchors; B after the end. Played by a teleop session with hands "controllers" and the
// scripted run's IK settings, it drives the same motion through the whole teleop path. Throws
// ConfigError (a task without a demonstrator).
std::vector<host::teleop::TimedMessage> demonstrator_trace(const std::string& task,
                                                           std::uint64_t seed);
// `episodes` of them in one trace (seeds seed, seed + 1, ...), each starting one tick after the
// last one's B: `avaloha teleop --episodes N` plays one a session.
std::vector<host::teleop::TimedMessage> demonstrator_traces(const std::string& task,
                                                            std::uint64_t seed, int episodes);
// The run config that plays such a trace (the scripted run's IK settings, hands controllers).
RunConfig demonstrator_teleop_config(const std::string& task, std::uint64_t seed,
                                     const std::string& trace);

// A teleop config made ready for the headset page: its input is the page (a trace or
// inputs_from is refused, ConfigError naming `where`), the sim is held to the wall clock, the
// eye cameras are rendered unless synthetic eyes stand in, and browser settings are there.
void prepare_browser_session(RunConfig& config, const std::string& where);

}  // namespace avaloha::app
