// The headset page's messages to the host (WebSocket text or the WebRTC data channel): JSON,
// size-limited, checked against one schema per type; anything else is refused with the reason.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "host/teleop.hpp"

namespace avaloha::app::browser {

// A pose message comes 72-120 times a second; an SDP answer is the largest thing a page sends.
inline constexpr std::size_t kMaxPoseBytes = 4096;
inline constexpr std::size_t kMaxMessageBytes = 65536;
inline constexpr std::size_t kMaxTimingsPerReport = 256;

enum class PageKind : std::uint8_t {
  kHello,    // the page's capabilities: codecs it can decode, XR or desktop
  kPose,     // head, two controllers, triggers, grips, buttons (host::teleop::Message)
  kAnswer,   // the SDP answer to the host's offer
  kIce,      // one ICE candidate of the page
  kPong,     // the answer to a ping (clock offset and round trip)
  kTimings,  // per video frame: decoded and drawn on the page's clock
  kRequest,  // start / stop / discard from the page's buttons or keys
  kVideo,    // the page asks for a video path: "webrtc" or "jpeg" (the fallback)
};
const char* page_kind_name(PageKind k) noexcept;

struct FrameTiming {
  std::int64_t id = 0;    // the capture tick drawn into the frame
  double decoded_ms = 0;  // page clock (performance.now())
  double drawn_ms = 0;    // the XR (or window) frame that first drew it
};

struct PageMessage {
  PageKind kind = PageKind::kHello;
  host::teleop::Message pose;       // kPose (stamp_ms: the page's clock when sent)
  std::vector<std::string> codecs;  // kHello: "h264", "vp8" the page decodes
  std::string mode;                 // kHello: "xr" | "desktop"; kVideo: webrtc | jpeg
  std::string sdp;                  // kAnswer
  std::string candidate, sdp_mid;   // kIce
  int mline = 0;                    // kIce
  std::int64_t ping = 0;            // kPong: the ping's id
  double page_ms = 0;               // kPong: the page's clock when it answered
  double epoch_ms = -1;  // kPong: the same instant as Unix time (performance.timeOrigin + now)
  std::vector<FrameTiming> frames;      // kTimings: by the id read from the image (JPEG)
  std::vector<FrameTiming> rtp_frames;  // kTimings: by RTP timestamp (WebRTC)
  // kTimings: [RTP timestamp, id read from the image] of frames the page read both of: what
  // ties the sender's RTP clock (random base) to the capture ticks.
  std::vector<std::pair<std::uint32_t, std::int64_t>> anchors;
  std::string request;  // kRequest: start | stop | discard
};

// One message of text; nullopt with `why` set ("pose: head needs 7 numbers") when it is not one
// the host takes. Never throws.
std::optional<PageMessage> parse_page_message(std::string_view text, std::string& why);

// A pose message as the page writes it (tests, the fuzz corpus and the desktop mode's twin).
std::string pose_json(const host::teleop::Message& m);

}  // namespace avaloha::app::browser
