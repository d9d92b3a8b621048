// Registers the UVC camera backend (RealSense D405, ZED Mini side by side) with sessions.
#pragma once

namespace avaloha::app {

// Call once at start in a program that links avaloha::app_uvc (OpenCV videoio).
void register_uvc_cameras();

}  // namespace avaloha::app
