// Records the loop's ticks as one HDF5 episode in the AV-ALOHA / ALOHA layout, on a writer
// thread fed through a bounded queue of preallocated slots; the file gets its final name only
// when complete, so a crash or Ctrl-C never leaves a half episode under an episode's name.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "host/episode_writer.hpp"
#include "host/loop.hpp"
#include "host/spsc_cursor.hpp"

namespace avaloha::host {

struct EpisodeInfo {
  std::string path;  // final name, e.g. data/episode_0.hdf5; must not exist yet
  std::string task;
  std::uint64_t seed = 0;
  double fps = 25.0;
  bool sim = true;
  std::string backend;
  std::vector<std::string> joint_names;  // qpos / action column names
  struct Camera {
    std::string name;
    int width = 0, height = 0;
  };
  std::vector<Camera> cameras;  // in the order of TickRecord::frames
  int compression = 1;          // gzip level for images (0 = none)
  // Extra float32 rows per tick under /observations (e.g. all_qpos: the simulation's full state);
  // a name that starts with '/' is at the file's root instead (/policy_action).
  std::vector<std::pair<std::string, int>> extras;
  int queue_ticks = 16;  // slots between the loop and the writer
  // Simulation: the loop waits (bounded) for a free slot, since a dropped tick would break the
  // episode; hardware: it never waits and counts the drop.
  bool wait_when_full = true;
  std::int64_t wait_bound_ns = 5'000'000'000;
  // Crash-safe writing (HDF5 SWMR): a flush point at least every flush_s of the episode and of
  // the writer's wall clock, so a process killed at any moment (SIGKILL, OOM) leaves a file
  // recover_episode opens with every row up to the last flush point. false: written whole only
  // when finished (a killed run leaves nothing readable).
  bool durable = true;
  double flush_s = 0.25;
};

// The dataset a crash-safe recording keeps its last flush point in (rows); removed at finish.
inline constexpr const char* kFlushedRowsDataset = "recording_flushed_rows";

// What recover_episode found and wrote.
struct RecoveredEpisode {
  std::string path;           // the episode written
  std::int64_t ticks = 0;     // rows recovered (the last flush point, or more)
  bool was_finished = false;  // the file was a finished episode (nothing to recover)
};
// Turns what a killed recording left (`partial`, usually <episode>.partial) into an episode at
// `out` (must not exist): every dataset cut to the rows all of them hold, checksums computed
// afresh, root attribute "recording_cut" saying so. Throws std::runtime_error naming the file.
RecoveredEpisode recover_episode(const std::string& partial, const std::string& out);

// "data/episode_{n}.hdf5": the first n with neither the file nor its .partial on disk, so running
// a config again adds an episode instead of refusing to overwrite one. A pattern without "{n}"
// is the path itself.
std::string next_numbered_path(const std::string& pattern);

class EpisodeRecorder final : public EpisodeWriter {
 public:
  // Creates <path>.partial and the datasets; throws std::runtime_error naming the file.
  explicit EpisodeRecorder(EpisodeInfo info);
  ~EpisodeRecorder() override;  // an unfinished episode stays .partial
  EpisodeRecorder(const EpisodeRecorder&) = delete;
  EpisodeRecorder& operator=(const EpisodeRecorder&) = delete;

  void on_tick(const TickRecord& r) noexcept override;
  // True once recording stopped (the disk filled, or a write failed): later ticks are not
  // written, and what was written stays a readable episode.
  bool failed() const noexcept override { return write_failed_.load(); }
  // The next tick's row of extra dataset `index` (call before that tick's on_tick).
  void stage_extra(std::size_t index, std::span<const double> row) noexcept override;

  // A whole table written at finish as a float64 dataset (e.g. "teleop/messages": the operator's
  // input stream), with its column names and SHA-256 as attributes. Not for the tick.
  void add_table(const std::string& name, std::vector<std::string> columns,
                 std::vector<double> values) override;
  // Extra root attributes, written at finish.
  void set_attribute(const std::string& name, const std::string& value) override;
  void set_attribute(const std::string& name, double value) override;
  void set_attribute(const std::string& name, std::int64_t value) override;
  // Drains the queue, writes the attributes, closes and renames to the final path. Returns false
  // (error() says why) if anything failed: the data then stays in <path>.partial. After a full
  // disk that is a readable episode of the ticks before it (attribute "recording_stopped").
  bool finish() override;
  // Closes and removes the .partial: for a run that never started.
  void discard() noexcept override;

  std::int64_t recorded() const noexcept override { return written_.load(); }
  std::int64_t dropped() const noexcept override { return dropped_.load(); }
  // Writer-thread time spent in HDF5 (compression included), and the copy in on_tick.
  std::int64_t write_ns() const noexcept override { return write_ns_.load(); }
  std::int64_t copy_ns() const noexcept override { return copy_ns_.load(); }
  // Flush points so far, the rows at the last one, and the writer's time spent in them.
  std::int64_t flushes() const noexcept { return flushes_.load(); }
  std::int64_t flushed_rows() const noexcept { return flushed_rows_.load(); }
  std::int64_t flush_ns() const noexcept { return flush_ns_.load(); }
  const std::string& error() const noexcept override { return error_; }
  const std::string& partial_path() const noexcept override { return partial_; }
  const std::string& path() const noexcept override { return info_.path; }

  // The version string stored in every episode (git describe at configure time).
  static const char* code_version() noexcept;

 private:
  struct Slot;
  struct File;
  void writer_main();
  bool reopen_for_finish();
  bool keep_reserve(std::string& why) noexcept;
  void release_reserve() noexcept;

  EpisodeInfo info_;
  SpscCursor cursor_;  // over slots_
  std::string partial_;
  std::unique_ptr<File> file_;
  std::vector<std::unique_ptr<Slot>> slots_;
  std::vector<std::vector<double>> extra_staging_;
  std::atomic<std::int64_t> written_{0}, dropped_{0}, write_ns_{0}, copy_ns_{0};
  std::atomic<bool> write_failed_{false};
  std::atomic<std::int64_t> flushes_{0}, flushed_rows_{0}, flush_ns_{0};
  int sync_fd_ = -1;  // the file's descriptor for fdatasync at flush points
  // Space held past the end of the file (fallocate, KEEP_SIZE) so that a disk that fills never
  // fails an HDF5 write: recording stops when the next tick's reserve cannot be had, with room
  // left to close the file whole. -1: the file system cannot reserve (writes may then fail).
  int fd_ = -1;
  std::int64_t reserve_bytes_ = 0;
  std::string failure_;  // set by the writer before write_failed_
  // SHA-256 of each dataset's rows as stored (qpos, qvel, action, extras, cameras), fed by the
  // writer after each whole row, written as the dataset's "sha256" attribute at finish.
  struct Digests;
  std::unique_ptr<Digests> digests_;
  bool digests_valid_ = true;  // writer thread until finish
  std::thread writer_;
  std::vector<std::pair<std::string, std::string>> text_attrs_;
  std::vector<std::pair<std::string, double>> number_attrs_;
  std::vector<std::pair<std::string, std::int64_t>> int_attrs_;
  struct Table {
    std::string name;
    std::vector<std::string> columns;
    std::vector<double> values;
  };
  std::vector<Table> tables_;
  bool write_tables();
  std::string error_;
  bool finished_ = false;
};

}  // namespace avaloha::host
