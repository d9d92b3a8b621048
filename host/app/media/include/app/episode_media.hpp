// Episode cameras as pictures: a tiled video of every camera, and a contact sheet.
#pragma once

#include <opencv2/videoio.hpp>
#include <string>

#include "host/episode_reader.hpp"

namespace avaloha::app {

// An MP4 writer: H.264 where the system's FFmpeg has an encoder for it (a quarter of MPEG-4 part
// 2's size at the same look), else MPEG-4 part 2. Check isOpened().
cv::VideoWriter open_mp4(const std::string& path, double fps, cv::Size size);

// False when the file cannot be written; throws std::runtime_error for a bad episode.
bool write_camera_video(const host::EpisodeReader& episode, const std::string& path);
bool write_contact_sheet(const host::EpisodeReader& episode, const std::string& path, int columns);

}  // namespace avaloha::app
