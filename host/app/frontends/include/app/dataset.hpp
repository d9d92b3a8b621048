// A dataset of scripted demonstrations: one HDF5 episode per kept demonstration and index.json
// with every attempt's seed, outcome and stages; resumable after an interruption without losing
// or repeating an episode, and locked so that two collections never share a folder.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "app/scripted_episode.hpp"

namespace avaloha::app {

struct CollectRequest {
  std::string task = "peg_insertion";
  int episodes = 10;                // successful episodes wanted in the folder
  std::uint64_t first_seed = 0;     // later attempts count up, skipping seeds already tried
  int max_attempts = 0;             // in the folder's whole history; 0: 2 x episodes
  std::string out;                  // the dataset folder
  std::string cameras = "480x640";  // HEIGHTxWIDTH of all six cameras, or none
  bool keep_failed = false;         // failed demonstrations kept (success = 0) instead of dropped
  bool two_arm = false;  // also <out>_2arms: kept episodes re-rendered in the 2-arm scene
  int compression = 1;
  // lerobot: `out` is one LeRobot v3.0 dataset the kept episodes are appended to as they are
  // recorded (index.json beside meta/ lists the attempts, "file": "lerobot:N" for episode N).
  RecordFormat format = RecordFormat::kHdf5;
  std::string codec = "h264", task_text;
  const std::atomic<bool>* stop = nullptr;
  // DAgger episodes instead of demonstrations (collect --dagger): `driver` (an ACT checkpoint;
  // empty: hold, the demonstrator doing it all) drives and the demonstrator takes over on the
  // rule. The folder's index says which, and a folder of the other kind is refused.
  std::optional<DaggerConfig> dagger;
  std::string driver;
  std::int64_t max_ticks = 1500;
  // Demonstrations matched to other folders' (collect --match-ticks): collect until the kept
  // episodes' ticks reach the demonstrated ticks of these folders (demonstrated_ticks), with
  // `episodes` as a cap. Behaviour cloning's arm of a DAgger comparison, at the same expert ticks.
  std::vector<std::string> match;
};

// One attempt, as it went into the index (for progress lines).
struct CollectAttempt {
  EpisodeResult result;
  std::string file;             // the kept episode's file name; empty when dropped
  int kept = 0;                 // episodes in the folder after it
  std::int64_t kept_ticks = 0;  // their ticks
};

struct CollectReport {
  int kept = 0, wanted = 0, attempts = 0, successes = 0;  // attempts: all in the index
  std::int64_t kept_ticks = 0;                            // the kept episodes' ticks
  std::int64_t target_ticks = -1;  // with `match`: the ticks to reach; -1 without
  bool done() const noexcept {     // what was asked is there
    return target_ticks >= 0 ? kept_ticks >= target_ticks : kept >= wanted;
  }
  bool resumed = false, interrupted = false;
  std::string index_path;
  nlohmann::json to_json(const std::string& task, const std::string& out) const;
};

// Collects until `episodes` are kept, the attempts run out or `stop` is set; `on_resume` hears
// how many episodes the folder already held (when it held any), `on_attempt` each attempt. Throws
// ConfigError naming the flag or the file at fault (bad --cameras, a folder of another task or
// camera size, a torn index, a listed episode that is missing, a folder another collection holds).
CollectReport collect_dataset(const CollectRequest& request,
                              const std::function<void(const CollectAttempt&)>& on_attempt = {},
                              const std::function<void(int kept)>& on_resume = {});

// The ticks of a dataset folder an expert demonstrated, as a trainer with operator labels counts
// them: every tick of a kept demonstration, the demonstrator's or operator's ticks of a kept
// DAgger episode (its index's dagger.expert_ticks). ConfigError naming the folder when it holds
// no index.
std::int64_t demonstrated_ticks(const std::string& folder);

// "480x640" -> {480, 640}; "none" -> {0, 0}; ConfigError otherwise.
std::pair<int, int> parse_camera_size(const std::string& text);

}  // namespace avaloha::app
