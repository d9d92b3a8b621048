// What a session records an episode through, whatever the format (our HDF5 episode, a LeRobot
// v3.0 dataset): the loop's ticks as a sink, the episode's attributes and tables, and its end
// (kept whole under its name, or discarded leaving nothing).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "host/loop.hpp"

namespace avaloha::host {

class EpisodeWriter : public TickSink {
 public:
  // The next tick's row of extra series `index` (call before that tick's on_tick).
  virtual void stage_extra(std::size_t index, std::span<const double> row) noexcept = 0;
  // A whole table written at the end (e.g. "teleop/messages"). Not for the tick.
  virtual void add_table(const std::string& name, std::vector<std::string> columns,
                         std::vector<double> values) = 0;
  virtual void set_attribute(const std::string& name, const std::string& value) = 0;
  virtual void set_attribute(const std::string& name, double value) = 0;
  virtual void set_attribute(const std::string& name, std::int64_t value) = 0;
  // Saves the episode; false (error() says why) if anything failed.
  virtual bool finish() = 0;
  // Removes whatever the episode wrote: nothing of it stays.
  virtual void discard() noexcept = 0;
  virtual std::int64_t recorded() const noexcept = 0;
  virtual std::int64_t dropped() const noexcept = 0;
  // Time spent off the tick thread writing (encoding, compressing), and in on_tick copying.
  virtual std::int64_t write_ns() const noexcept = 0;
  virtual std::int64_t copy_ns() const noexcept = 0;
  virtual const std::string& error() const noexcept = 0;
  // Where the kept episode is (a file, or "DIR#episode_index" in a dataset).
  virtual const std::string& path() const noexcept = 0;
  // What an unfinished episode left for `avaloha recover` (empty: nothing).
  virtual const std::string& partial_path() const noexcept = 0;
};

}  // namespace avaloha::host
