// Episode cameras as pictures: a tiled video of every camera, and a contact sheet.
#pragma once

#include <string>

#include "host/episode_reader.hpp"

namespace avaloha::cli {

// False when the file cannot be written; throws std::runtime_error for a bad episode.
bool write_camera_video(const host::EpisodeReader& episode, const std::string& path);
bool write_contact_sheet(const host::EpisodeReader& episode, const std::string& path, int columns);

}  // namespace avaloha::cli
