// The formats a session records its episode in: our HDF5 episode, built in, and those the programs
// that link them register (lerobot: FFmpeg's encoders), made through one registry.
#pragma once

#include <functional>
#include <memory>

#include "app/run_config.hpp"
#include "host/episode_recorder.hpp"
#include "host/episode_writer.hpp"

namespace avaloha::app {

// Makes the episode's writer from what the session knows of it (joints, cameras, rate, task) and
// the run config's record section. Throws ConfigError naming what is wrong.
using EpisodeWriterFactory = std::function<std::unique_ptr<host::EpisodeWriter>(
    const host::EpisodeInfo& info, const RecordConfig& record)>;

void register_episode_format(RecordFormat format, EpisodeWriterFactory factory);
bool has_episode_format(RecordFormat format);
// The writer of `record.format`. Throws ConfigError when this program has not that format.
std::unique_ptr<host::EpisodeWriter> make_episode_writer(const host::EpisodeInfo& info,
                                                         const RecordConfig& record);

}  // namespace avaloha::app
