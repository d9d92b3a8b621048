// The parts a session is assembled from besides its backend and controller: the sinks that keep
// every tick in memory and follow the stage, and what a run leaves behind (numbered episode
// names, the trajectory, the black box, the report), and the session's parts themselves.
// Private to the session.
#pragma once

#include <atomic>
#include <cstddef>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <vector>

#include "app/backend.hpp"
#include "app/controller_registry.hpp"
#include "app/session.hpp"
#include "host/episode_recorder.hpp"
#include "host/kin_solver.hpp"
#include "host/lcm_telemetry.hpp"
#include "host/loop.hpp"
#include "sim/world.hpp"

namespace avaloha::app::detail {

// Keeps every tick in memory (preallocated), written out as trajectory.csv after the loop.
class MemoryRecorder final : public host::TickSink {
 public:
  explicit MemoryRecorder(std::size_t capacity) { rows_.reserve(capacity); }
  void on_tick(const host::TickRecord& r) noexcept override {
    if (rows_.size() < rows_.capacity())
      rows_.push_back(r);
    else
      ++dropped_;
  }
  const std::vector<host::TickRecord>& rows() const { return rows_; }
  std::size_t dropped() const { return dropped_; }

 private:
  std::vector<host::TickRecord> rows_;
  std::size_t dropped_ = 0;
};

// The one stage tracker: the in-process world's stage after every tick (no allocation), and the
// whole simulation state for an episode that asks for it (the 2-arm re-render).
class StageSink final : public host::TickSink {
 public:
  StageSink(const sim::World* world, std::size_t capacity, host::EpisodeWriter* all_qpos_to)
      : world_(world), all_qpos_to_(all_qpos_to) {
    stages_.reserve(capacity);
  }
  void on_tick(const host::TickRecord&) noexcept override {
    if (!world_) return;
    const int stage = world_->stage();
    last_.store(stage, std::memory_order_relaxed);
    if (stages_.size() < stages_.capacity()) stages_.push_back(stage);
    if (all_qpos_to_)
      all_qpos_to_->stage_extra(
          0, std::span<const double>(world_->data()->qpos,
                                     static_cast<std::size_t>(world_->qpos_count())));
  }
  const std::vector<int>& stages() const { return stages_; }
  int last() const noexcept { return last_.load(std::memory_order_relaxed); }

 private:
  std::atomic<int> last_{-1};
  const sim::World* world_;
  host::EpisodeWriter* all_qpos_to_;
  std::vector<int> stages_;
};

// Hands the episode only the ticks of a teleop episode (from the start gesture to the stop).

// Writes a whole file and says whether it is whole (a full disk fails the flush or the close).
bool write_file(const std::filesystem::path& path, const std::string& text,
                std::vector<std::string>& errors);
std::string black_box_text(const host::Loop& loop, const Backend& b);
std::string trajectory_text(const std::vector<std::string>& names,
                            const std::vector<host::TickRecord>& rows);

}  // namespace avaloha::app::detail

namespace avaloha::app {

struct Session::Parts {
  Backend backend;
  host::LoopConfig lc;
  std::unique_ptr<host::KinSolver> ik;
  std::unique_ptr<SessionController> kind;  // the type's rules; outlives its controller
  std::unique_ptr<host::Controller> controller;
  std::unique_ptr<host::EpisodeWriter> episode;
  std::unique_ptr<host::LcmTelemetry> telemetry;
  std::unique_ptr<detail::MemoryRecorder> memory;
  std::unique_ptr<detail::StageSink> stages;
  std::unique_ptr<host::TeeSink> tee;
  std::unique_ptr<host::Loop> loop;
};

}  // namespace avaloha::app
