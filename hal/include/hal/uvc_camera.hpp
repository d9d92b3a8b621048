// Cameras over V4L2 through OpenCV: a RealSense D405 as a plain UVC device, and the ZED Mini's
// side-by-side stereo frame split into a left and a right camera. A capture thread keeps the
// newest frame in a lock-free triple buffer, so latest() never waits on the device.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hal/robot.hpp"

namespace avaloha::hal {

struct UvcConfig {
  std::string name;    // the camera's name; a stereo device gives <name>_left and <name>_right
  std::string device;  // /dev/videoN, or a video file (tests, replays: played at `fps`)
  int width = 640;     // of one camera (a stereo device delivers 2 * width)
  int height = 480;
  double fps = 30.0;
  bool stereo = false;  // side-by-side: left half = left eye
  int open_timeout_ms = 3000;
};

struct UvcCounters {
  std::uint64_t frames = 0;
  std::uint64_t read_failures = 0;  // the device gave no frame (unplugged, busy, end of file)
  std::uint64_t wrong_size = 0;     // a frame whose size was not the configured one (dropped)
};

class UvcCamera;

// One device and its capture thread; owns one camera, or two for a stereo device.
class UvcDevice {
 public:
  // nullptr with `why` set (naming the device and what to check) when it cannot be opened.
  static std::unique_ptr<UvcDevice> open(const UvcConfig& config, std::string& why);
  ~UvcDevice();
  UvcDevice(const UvcDevice&) = delete;
  UvcDevice& operator=(const UvcDevice&) = delete;

  int camera_count() const noexcept { return static_cast<int>(cameras_.size()); }
  Camera& camera(int i) noexcept;
  UvcCounters counters() const noexcept;
  bool running() const noexcept { return !stopped_.load(); }
  // Waits until `count` frames have been delivered in all, or the device has stopped, or
  // `timeout` passed; true when the frames are there. For callers that follow a device (tests,
  // bring-up), never the loop: latest() does not wait.
  bool wait_for_frames(std::uint64_t count, std::chrono::milliseconds timeout);
  // Waits until the capture has stopped (a recording's end, a lost device); false on timeout.
  bool wait_stopped(std::chrono::milliseconds timeout);

 private:
  struct Impl;
  explicit UvcDevice(std::unique_ptr<Impl> impl);
  void capture_main();

  std::unique_ptr<Impl> impl_;
  std::vector<std::unique_ptr<UvcCamera>> cameras_;
  std::atomic<bool> stop_{false}, stopped_{false};
  std::atomic<std::uint64_t> frames_{0}, read_failures_{0}, wrong_size_{0};
  std::mutex progress_mutex_;  // with progress_: a frame delivered, the capture stopped
  std::condition_variable progress_;
  std::thread thread_;
};

// One camera's frames: the capture thread publishes, the loop takes the newest.
class UvcCamera final : public Camera {
 public:
  UvcCamera(std::string name, int width, int height);
  std::string_view name() const noexcept override { return name_; }
  int width() const noexcept override { return width_; }
  int height() const noexcept override { return height_; }
  IoStatus latest(FrameView& out) noexcept override;

  // Producer side (the capture thread): fill back(), then publish().
  std::uint8_t* back() noexcept { return buffers_[back_].data(); }
  void publish(std::int64_t stamp_ns, std::uint64_t sequence) noexcept;

 private:
  static constexpr std::uint8_t kFresh = 0x4;
  std::string name_;
  int width_, height_;
  std::array<std::vector<std::uint8_t>, 3> buffers_;
  std::array<std::int64_t, 3> stamps_{};
  std::array<std::uint64_t, 3> sequences_{};
  std::uint8_t back_ = 0, front_ = 1;
  std::atomic<std::uint8_t> middle_{2};  // index | kFresh
};

}  // namespace avaloha::hal
