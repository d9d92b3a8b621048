// UVC cameras from a recorded side-by-side video (no device needed): the ZED split gives each eye
// its half, frames are newest-first and never torn, a camera that stops delivering goes stale,
// a wrong frame size is refused, and a missing device says what to check.
#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/videoio.hpp>
#include <thread>

#include "hal/uvc_camera.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;

// A side-by-side stereo recording: left eye red, right eye blue (BGR order on disk).
fs::path stereo_video(int w, int h, int frames) {
  const auto p =
      fs::path(::testing::TempDir()) / ("avaloha_sbs_" + std::to_string(getpid()) + ".avi");
  cv::VideoWriter out(p.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30,
                      cv::Size(2 * w, h));
  EXPECT_TRUE(out.isOpened());
  for (int i = 0; i < frames; ++i) {
    cv::Mat f(h, 2 * w, CV_8UC3);
    f(cv::Rect(0, 0, w, h)).setTo(cv::Scalar(0, 0, 255));
    f(cv::Rect(w, 0, w, h)).setTo(cv::Scalar(255, 0, 0));
    out.write(f);
  }
  return p;
}

std::array<double, 3> mean_rgb(const hal::FrameView& f) {
  std::array<double, 3> m{};
  const int n = f.width * f.height;
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c)
      m[c] += f.rgb[3 * i + c];
  for (auto& v : m)
    v /= n;
  return m;
}

TEST(UvcCamera, TheZedFrameSplitsIntoLeftAndRightEyes) {
  const auto video = stereo_video(64, 48, 15);
  hal::UvcConfig c;
  c.name = "zed_cam";
  c.device = video.string();
  c.width = 64;
  c.height = 48;
  c.fps = 100;
  c.stereo = true;
  std::string why;
  auto dev = hal::UvcDevice::open(c, why);
  ASSERT_TRUE(dev) << why;
  ASSERT_EQ(dev->camera_count(), 2);
  hal::Camera& left = dev->camera(0);
  hal::Camera& right = dev->camera(1);
  EXPECT_EQ(left.name(), "zed_cam_left");
  EXPECT_EQ(right.name(), "zed_cam_right");
  hal::FrameView lf, rf;
  int fresh = 0;
  std::uint64_t last_seq = 0;
  // Each delivered frame, as it comes (however late a busy machine delivers it).
  for (std::uint64_t n = 1; dev->wait_for_frames(n, std::chrono::seconds(30)); ++n) {
    if (left.latest(lf) != hal::IoStatus::kOk) continue;
    ++fresh;
    EXPECT_GT(lf.sequence, last_seq) << "newest first, never an old frame again";
    last_seq = lf.sequence;
    ASSERT_EQ(lf.width, 64);
    const auto l = mean_rgb(lf);
    EXPECT_GT(l[0], 200) << "left eye is red";
    EXPECT_LT(l[2], 60);
  }
  EXPECT_GE(fresh, 5);
  ASSERT_EQ(right.latest(rf), hal::IoStatus::kOk);
  const auto r = mean_rgb(rf);
  EXPECT_GT(r[2], 200) << "right eye is blue";
  EXPECT_LT(r[0], 60);
  // The recording ended: the camera stops delivering and says so, keeping the last frame.
  EXPECT_TRUE(dev->wait_stopped(std::chrono::seconds(30)));
  EXPECT_FALSE(dev->running());
  left.latest(lf);
  EXPECT_EQ(left.latest(lf), hal::IoStatus::kStale);
  EXPECT_NE(lf.rgb, nullptr);
  EXPECT_EQ(dev->counters().frames, 15u);
}

TEST(UvcCamera, AWrongFrameSizeIsRefusedAndAMissingDeviceIsNamed) {
  const auto video = stereo_video(64, 48, 5);
  hal::UvcConfig c;
  c.name = "cam_high";
  c.device = video.string();
  c.width = 64;  // but the file is 128 wide and this is not a stereo camera
  c.height = 48;
  c.fps = 200;
  std::string why;
  auto dev = hal::UvcDevice::open(c, why);
  ASSERT_TRUE(dev) << why;
  ASSERT_TRUE(dev->wait_stopped(std::chrono::seconds(30)));
  hal::FrameView f;
  EXPECT_EQ(dev->camera(0).latest(f), hal::IoStatus::kStale);
  EXPECT_EQ(dev->counters().wrong_size, 5u);
  EXPECT_EQ(dev->counters().frames, 0u);

  c.device = "/dev/video_avaloha_none";
  EXPECT_FALSE(hal::UvcDevice::open(c, why));
  EXPECT_NE(why.find("/dev/video_avaloha_none"), std::string::npos) << why;
  c.device = "http://camera";
  EXPECT_FALSE(hal::UvcDevice::open(c, why));
  EXPECT_NE(why.find("neither a /dev/video device nor a video file"), std::string::npos) << why;
}

}  // namespace
}  // namespace avaloha::testing
