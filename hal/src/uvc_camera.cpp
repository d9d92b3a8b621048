// UVC cameras: OpenCV VideoCapture (V4L2 backend for devices) on a capture thread.
#include "hal/uvc_camera.hpp"

#include <sys/stat.h>

#include <chrono>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

namespace avaloha::hal {

UvcCamera::UvcCamera(std::string name, int width, int height)
    : name_(std::move(name)), width_(width), height_(height) {
  for (auto& b : buffers_)
    b.assign(static_cast<std::size_t>(width) * height * 3, 0);
}

void UvcCamera::publish(std::int64_t stamp_ns, std::uint64_t sequence) noexcept {
  stamps_[back_] = stamp_ns;
  sequences_[back_] = sequence;
  back_ =
      middle_.exchange(static_cast<std::uint8_t>(back_ | kFresh), std::memory_order_acq_rel) & 0x3;
}

IoStatus UvcCamera::latest(FrameView& out) noexcept {
  IoStatus s = IoStatus::kStale;
  if (middle_.load(std::memory_order_acquire) & kFresh) {
    front_ = middle_.exchange(front_, std::memory_order_acq_rel) & 0x3;
    s = IoStatus::kOk;
  }
  out = {buffers_[front_].data(), width_, height_, stamps_[front_], sequences_[front_]};
  return s;
}

struct UvcDevice::Impl {
  UvcConfig config;
  cv::VideoCapture capture;
  bool is_file = false;
};

UvcDevice::UvcDevice(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

std::unique_ptr<UvcDevice> UvcDevice::open(const UvcConfig& c, std::string& why) {
  if (c.width <= 0 || c.height <= 0 || !(c.fps > 0)) {
    why = "camera " + c.name + ": width, height and fps must be > 0";
    return nullptr;
  }
  auto impl = std::make_unique<Impl>();
  impl->config = c;
  struct stat st {};
  impl->is_file = ::stat(c.device.c_str(), &st) == 0 && S_ISREG(st.st_mode);
  const bool is_device = !impl->is_file && c.device.rfind("/dev/", 0) == 0;
  if (!impl->is_file && !is_device) {
    why =
        "camera " + c.name + ": '" + c.device + "' is neither a /dev/video device nor a video file";
    return nullptr;
  }
  const int delivered_width = c.stereo ? 2 * c.width : c.width;
  if (is_device) {
    const std::vector<int> params = {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, c.open_timeout_ms};
    impl->capture.open(c.device, cv::CAP_V4L2, params);
    if (impl->capture.isOpened()) {
      impl->capture.set(cv::CAP_PROP_FRAME_WIDTH, delivered_width);
      impl->capture.set(cv::CAP_PROP_FRAME_HEIGHT, c.height);
      impl->capture.set(cv::CAP_PROP_FPS, c.fps);
    }
  } else {
    impl->capture.open(c.device, cv::CAP_ANY);
  }
  if (!impl->capture.isOpened()) {
    why = "camera " + c.name + ": cannot open " + c.device +
          (is_device ? " (is it plugged in? `v4l2-ctl --list-devices` lists the video devices; "
                       "a D405 shows several, use its RGB node; is your user in group video?)"
                     : " (not a video OpenCV can read)");
    return nullptr;
  }
  auto dev = std::unique_ptr<UvcDevice>(new UvcDevice(std::move(impl)));
  if (c.stereo) {
    dev->cameras_.push_back(std::make_unique<UvcCamera>(c.name + "_left", c.width, c.height));
    dev->cameras_.push_back(std::make_unique<UvcCamera>(c.name + "_right", c.width, c.height));
  } else {
    dev->cameras_.push_back(std::make_unique<UvcCamera>(c.name, c.width, c.height));
  }
  dev->thread_ = std::thread([d = dev.get()] { d->capture_main(); });
  return dev;
}

UvcDevice::~UvcDevice() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
}

Camera& UvcDevice::camera(int i) noexcept {
  return *cameras_[static_cast<std::size_t>(i)];
}

UvcCounters UvcDevice::counters() const noexcept {
  return {frames_.load(), read_failures_.load(), wrong_size_.load()};
}

void UvcDevice::capture_main() {
  const UvcConfig& c = impl_->config;
  const MonotonicClock clock;
  const std::int64_t period = static_cast<std::int64_t>(1e9 / c.fps);
  std::int64_t next = clock.now_ns();
  cv::Mat bgr, rgb;
  std::uint64_t sequence = 0;
  while (!stop_.load()) {
    if (impl_->is_file) {  // a file plays at the camera's rate, as the device would deliver
      next += period;
      MonotonicClock().sleep_until(next);
    }
    if (!impl_->capture.read(bgr) || bgr.empty()) {
      read_failures_.fetch_add(1);
      if (impl_->is_file) break;  // end of the recording: the camera stops delivering
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      continue;
    }
    const int want_w = c.stereo ? 2 * c.width : c.width;
    if (bgr.cols != want_w || bgr.rows != c.height) {
      wrong_size_.fetch_add(1);
      continue;
    }
    const std::int64_t stamp = clock.now_ns();
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    ++sequence;
    for (std::size_t i = 0; i < cameras_.size(); ++i) {
      const cv::Mat half = rgb(cv::Rect(static_cast<int>(i) * c.width, 0, c.width, c.height));
      cv::Mat dst(c.height, c.width, CV_8UC3, cameras_[i]->back());
      half.copyTo(dst);
      cameras_[i]->publish(stamp, sequence);
    }
    {
      std::lock_guard<std::mutex> lock(progress_mutex_);
      frames_.fetch_add(1);
    }
    progress_.notify_all();
  }
  {
    std::lock_guard<std::mutex> lock(progress_mutex_);
    stopped_.store(true);
  }
  progress_.notify_all();
}

bool UvcDevice::wait_for_frames(std::uint64_t count, std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(progress_mutex_);
  progress_.wait_for(lock, timeout, [&] { return frames_.load() >= count || stopped_.load(); });
  return frames_.load() >= count;
}

bool UvcDevice::wait_stopped(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(progress_mutex_);
  return progress_.wait_for(lock, timeout, [&] { return stopped_.load(); });
}

}  // namespace avaloha::hal
