// Rendering a simulation camera into an OpenCV image, for the commands that write pictures.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string_view>
#include <vector>

#include "sim/renderer.hpp"

namespace avaloha::cli {

// One frame of `camera` as a BGR image (OpenCV's order); `rgb` is the reused render buffer.
inline cv::Mat render_bgr(sim::Renderer& renderer, const mjData* data, std::string_view camera,
                          std::vector<std::uint8_t>& rgb) {
  rgb.resize(renderer.frame_bytes());
  renderer.render(data, camera, rgb);
  cv::Mat img(renderer.height(), renderer.width(), CV_8UC3, rgb.data()), bgr;
  cv::cvtColor(img, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

}  // namespace avaloha::cli
