// The camera devices of a run config opened as hal::UvcDevice (OpenCV's V4L2 capture).
#include "app/uvc_cameras.hpp"

#include "app/session.hpp"
#include "hal/uvc_camera.hpp"

namespace avaloha::app {

void register_uvc_cameras() {
  register_camera_opener([](const UvcDeviceConfig& d, Backend& b, const std::string& where) {
    hal::UvcConfig uc;
    uc.name = d.name;
    uc.device = d.device;
    uc.width = d.width;
    uc.height = d.height;
    uc.fps = d.fps;
    uc.stereo = d.stereo;
    std::string why;
    std::shared_ptr<hal::UvcDevice> dev = hal::UvcDevice::open(uc, why);
    if (!dev) throw ConfigError(where + ": " + why);
    for (int c = 0; c < dev->camera_count(); ++c)
      b.cameras.push_back(&dev->camera(c));
    b.devices.push_back(std::move(dev));
  });
}

}  // namespace avaloha::app
