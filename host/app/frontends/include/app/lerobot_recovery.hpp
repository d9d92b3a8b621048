// What a crash left in a LeRobot dataset that avaloha records into, put right (the live
// recorder's intent log, .avaloha_pending/): needs no FFmpeg, so `avaloha recover` has it too.
#pragma once

#include <string>
#include <vector>

namespace avaloha::app {

// The intent log's folder inside a dataset, while an episode is being saved.
inline constexpr const char* kLeRobotPending = ".avaloha_pending";

// An episode the intent log shows committed (info.json counts it) is kept; any other is taken
// out (its files removed, tasks and stats as they were before it); half-written files (*.partial,
// *.tmp) go. Returns what was done, one line each. The caller holds the dataset's lock.
std::vector<std::string> recover_lerobot_dataset(const std::string& dir);

}  // namespace avaloha::app
