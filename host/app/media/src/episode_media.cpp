// Episode cameras as pictures: every camera of every tick tiled into a video, and a contact
// sheet (cameras x moments). Used by `avaloha replay` and `avaloha demo`.
#include "app/episode_media.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

namespace avaloha::app {
namespace {

cv::Mat camera_mat(const host::EpisodeReader& ep, const std::string& cam, std::int64_t t) {
  std::vector<std::uint8_t> rgb;
  int w = 0, h = 0;
  ep.frame(cam, t, rgb, w, h);
  cv::Mat m(h, w, CV_8UC3, rgb.data());
  cv::Mat bgr;
  cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

// All cameras of one tick in a grid of three columns, each labelled.
cv::Mat tile(const host::EpisodeReader& ep, std::int64_t t, int cell_w, int cell_h) {
  const int n = static_cast<int>(ep.cameras().size());
  const int cols = std::min(3, n), rows = (n + cols - 1) / cols;
  cv::Mat out(rows * cell_h, cols * cell_w, CV_8UC3, cv::Scalar(20, 20, 20));
  for (int i = 0; i < n; ++i) {
    cv::Mat f = camera_mat(ep, ep.cameras()[i], t);
    cv::resize(f, f, cv::Size(cell_w, cell_h));
    f.copyTo(out(cv::Rect((i % cols) * cell_w, (i / cols) * cell_h, cell_w, cell_h)));
    cv::putText(out, ep.cameras()[i], cv::Point((i % cols) * cell_w + 4, (i / cols) * cell_h + 14),
                cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(255, 255, 255), 1);
  }
  cv::putText(out, "t " + std::to_string(t), cv::Point(4, out.rows - 6), cv::FONT_HERSHEY_SIMPLEX,
              0.4, cv::Scalar(255, 255, 0), 1);
  return out;
}

}  // namespace

cv::VideoWriter open_mp4(const std::string& path, double fps, cv::Size size) {
  cv::VideoWriter vw(path, cv::VideoWriter::fourcc('a', 'v', 'c', '1'), fps, size);
  if (!vw.isOpened()) vw.open(path, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps, size);
  return vw;
}

bool write_camera_video(const host::EpisodeReader& ep, const std::string& path) {
  const int cell_w = 320, cell_h = 240;
  const cv::Mat first = tile(ep, 0, cell_w, cell_h);
  const double fps = ep.number_attribute("fps", 25);
  cv::VideoWriter vw = open_mp4(path, fps, first.size());
  if (!vw.isOpened()) return false;
  for (std::int64_t t = 0; t < ep.ticks(); ++t)
    vw.write(tile(ep, t, cell_w, cell_h));
  return true;
}

bool write_contact_sheet(const host::EpisodeReader& ep, const std::string& path, int columns) {
  // Rows = cameras, columns = ticks evenly spread over the episode.
  const int cols = std::max(2, columns);
  const int w = 160, h = 120;
  const int n = static_cast<int>(ep.cameras().size());
  cv::Mat sheet(n * h, cols * w, CV_8UC3, cv::Scalar(20, 20, 20));
  for (int c = 0; c < cols; ++c) {
    const std::int64_t t = (ep.ticks() - 1) * c / (cols - 1);
    for (int i = 0; i < n; ++i) {
      cv::Mat f = camera_mat(ep, ep.cameras()[i], t);
      cv::resize(f, f, cv::Size(w, h));
      f.copyTo(sheet(cv::Rect(c * w, i * h, w, h)));
      if (i == 0)
        cv::putText(sheet, "t " + std::to_string(t), cv::Point(c * w + 3, 12),
                    cv::FONT_HERSHEY_SIMPLEX, 0.35, cv::Scalar(255, 255, 0), 1);
      if (c == 0)
        cv::putText(sheet, ep.cameras()[i], cv::Point(3, i * h + h - 5), cv::FONT_HERSHEY_SIMPLEX,
                    0.35, cv::Scalar(255, 255, 255), 1);
    }
  }
  return cv::imwrite(path, sheet);
}

}  // namespace avaloha::app
