// Records the loop's ticks straight into a LeRobot v3.0 dataset folder as the episode runs: each
// camera's frames go through a ring to an encoder thread of its own (an MP4 per episode and
// camera), the joints to a collector thread; at the episode's end the data file, the episode's
// row, tasks, stats and info are written, info.json last, through an intent log, so a crash loses
// at most the episode being recorded and the dataset stays whole. The next recorder to open the
// folder finishes or undoes what a crash left.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "app/mp4_video.hpp"
#include "host/episode_recorder.hpp"
#include "host/episode_writer.hpp"
#include "host/spsc_cursor.hpp"

namespace avaloha::app {

struct LeRobotRecordOptions {
  std::string task_text;  // LeRobot's task string; empty: the episode's task name
  // One encoder thread a camera (the cameras are the parallelism): x264's own frame threads would
  // multiply the threads past the cores and hold frames back at the episode's end.
  Mp4Options video{VideoCodec::kH264, 2, 30, 12, 1};
  int chunk_size = 1000;
};

class LeRobotRecorder final : public host::EpisodeWriter {
 public:
  // Opens (or makes) the dataset at info.path and starts the encoders. Throws ConfigError naming
  // the folder and what does not fit (another robot, rate or cameras than the dataset's).
  LeRobotRecorder(host::EpisodeInfo info, LeRobotRecordOptions options);
  ~LeRobotRecorder() override;  // an unfinished episode is discarded
  LeRobotRecorder(const LeRobotRecorder&) = delete;
  LeRobotRecorder& operator=(const LeRobotRecorder&) = delete;

  void on_tick(const host::TickRecord& r) noexcept override;
  bool failed() const noexcept override { return failed_.load(); }
  void stage_extra(std::size_t index, std::span<const double> row) noexcept override;
  // Tables have no place in a LeRobot dataset: kept beside it, under avaloha/<name>/.
  void add_table(const std::string& name, std::vector<std::string> columns,
                 std::vector<double> values) override;
  void set_attribute(const std::string& name, const std::string& value) override;
  void set_attribute(const std::string& name, double value) override;
  void set_attribute(const std::string& name, std::int64_t value) override;
  bool finish() override;
  void discard() noexcept override;
  std::int64_t recorded() const noexcept override { return recorded_.load(); }
  std::int64_t dropped() const noexcept override { return dropped_.load(); }
  // The encoders' CPU time (all cameras, the thread clocks: not inflated by sharing the cores).
  std::int64_t write_ns() const noexcept override { return write_ns_.load(); }
  std::int64_t copy_ns() const noexcept override { return copy_ns_.load(); }
  const std::string& error() const noexcept override { return error_; }
  const std::string& path() const noexcept override { return kept_; }
  const std::string& partial_path() const noexcept override { return none_; }
  std::int64_t episode_index() const noexcept { return episode_; }

 private:
  struct Camera;
  struct State;
  void stop_threads() noexcept;
  void commit();

  host::EpisodeInfo info_;
  LeRobotRecordOptions options_;
  std::unique_ptr<State> state_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  // The joints and extras of each tick, a row of `row_width_` doubles a slot.
  std::size_t row_width_ = 0;
  std::vector<std::vector<double>> rows_;
  host::SpscCursor row_cursor_;
  std::thread collector_;
  std::vector<double> collected_;  // the collector's rows, in order
  std::vector<std::vector<double>> extra_staging_;
  std::atomic<std::int64_t> recorded_{0}, dropped_{0}, write_ns_{0}, copy_ns_{0};
  std::atomic<bool> failed_{false};
  std::int64_t episode_ = 0;
  std::string error_, kept_, none_;
  bool done_ = false;
};

// Registers the lerobot format with sessions (run config `record.format: "lerobot"`).
void register_lerobot_recording();

}  // namespace avaloha::app
