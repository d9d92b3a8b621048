// The eyes to the headset over WebRTC (GStreamer's webrtcbin): one side-by-side track, H.264
// (x264enc, zerolatency) or VP8, and the unordered, no-retransmit data channel the page sends
// its poses on. Signalling goes through the caller (the server's WebSocket).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace avaloha::app::browser {

struct VideoOptions {
  std::string codec = "h264";  // h264 | vp8
  int eye_width = 1280, eye_height = 720;
  int fps = 30;
  int bitrate_kbps = 6000;
  // The one local address ICE may gather on (the server's --listen); empty, 0.0.0.0 or ::
  // mean every interface. ICE is UDP only and never asks a router for a port (no UPnP).
  std::string address;
};

class WebRtcPeer {
 public:
  struct Callbacks {
    std::function<void(std::string json)> signal;  // offer and ICE candidates for the page
    // A data-channel text message and the monotonic time (ns) it arrived; on GStreamer's thread.
    std::function<void(std::string_view text, std::int64_t received_ns)> data;
  };
  // Builds and starts the pipeline; the offer follows through `signal`. Throws ConfigError when
  // an element is missing (names the Debian package).
  WebRtcPeer(const VideoOptions& options, Callbacks callbacks);
  ~WebRtcPeer();
  WebRtcPeer(const WebRtcPeer&) = delete;
  WebRtcPeer& operator=(const WebRtcPeer&) = delete;

  void set_answer(const std::string& sdp);
  void add_ice(int mline, const std::string& candidate);
  // One side-by-side RGB frame (2 eye_width x eye_height) at stream time `pts_ns`; false when
  // the pipeline failed (error() says why). Copies the pixels.
  bool push(const std::uint8_t* rgb, std::int64_t pts_ns);
  bool connected() const noexcept;     // ICE connected or completed
  bool channel_open() const noexcept;  // the pose data channel
  std::string error() const;
  const VideoOptions& options() const noexcept;
  // Each frame's time in the encoder (ms), measured by probes on its two pads.
  std::vector<double> encode_ms() const;

  // The elements this needs, checked once: empty when all are there, else what to install.
  static std::string missing_elements(const std::string& codec);
  // The encoder and payloader of the stream (a gst-launch fragment from I420 in to RTP out):
  // the same text the peer's pipeline is built from, so a test can decode exactly it.
  static std::string encoder_description(const VideoOptions& options);
  // webrtcbin's "ice-gathering-state" as its nick (new, gathering, complete).
  std::string gathering_state() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace avaloha::app::browser
