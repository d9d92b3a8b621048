// The headset front end: page server, pose source, eye video (WebRTC or JPEG fallback), status,
// clock sync and the latency of every stage. Threads: the server's, GStreamer's, the video
// thread (frames, encoding hand-off), the status thread (10 Hz status, 1 Hz pings). The control
// tick only copies the eyes into a triple buffer and try-locks the pose ring.
#include "app/browser/headset.hpp"
#include "mono_clock.hpp"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <thread>

#include "app/browser/certificate.hpp"
#include "app/browser/server.hpp"
#include "app/browser/webrtc.hpp"
#include "app/teleop_inputs.hpp"
#include "app/teleop_sessions.hpp"
#include "avaloha_lcm/teleop_latency_t.hpp"
#include "host/lcm_telemetry.hpp"
#include "protocol/robot_description.hpp"

namespace avaloha::app::browser {

namespace tp = host::teleop;
using nlohmann::json;

namespace {

using detail::mono_ns;

// The frame id drawn into the image: 2 rows of 16 cells at the left eye's bottom-left corner,
// 24 bits of the capture tick and an 8-bit check (the page refuses a misread).
constexpr int kCodeColumns = 16, kCodeRows = 2;
int code_cell(int eye_width) {
  return std::max(4, eye_width / 160);
}
std::uint32_t code_word(std::int64_t id) {
  const auto v = static_cast<std::uint32_t>(id) & 0xFFFFFFu;
  const std::uint32_t check = ((v ^ (v >> 8) ^ (v >> 16)) & 0xFFu) ^ 0xA5u;
  return v | (check << 24);
}
void draw_code(std::uint8_t* rgb, int width, int height, int cell, std::int64_t id) {
  const std::uint32_t word = code_word(id);
  const int y0 = height - kCodeRows * cell;
  for (int bit = 0; bit < kCodeColumns * kCodeRows; ++bit) {
    const std::uint8_t v = (word >> bit) & 1u ? 255 : 0;
    const int cx = (bit % kCodeColumns) * cell, cy = y0 + (bit / kCodeColumns) * cell;
    for (int y = cy; y < cy + cell; ++y)
      std::memset(rgb + (static_cast<std::size_t>(y) * width + cx) * 3, v,
                  static_cast<std::size_t>(cell) * 3);
  }
}

struct Incoming {
  tp::Message message;
  std::int64_t received_ns = 0;
};

// Three buffers: the tick writes one, the video thread reads another, the third is the newest
// finished one. Neither side waits.
struct TripleBuffer {
  struct Slot {
    std::vector<std::uint8_t> rgb;
    std::int64_t id = 0, capture_ns = 0;
  };
  std::array<Slot, 3> slots;
  int back = 0, front = 1;
  std::atomic<int> ready{2};
  static constexpr int kFresh = 4;
  void resize(std::size_t bytes) {
    for (auto& s : slots)
      s.rgb.assign(bytes, 0);
  }
  Slot& writing() { return slots[static_cast<std::size_t>(back)]; }
  void publish() noexcept { back = ready.exchange(back | kFresh) & ~kFresh; }
  bool take() noexcept {
    if (!(ready.load() & kFresh)) return false;
    front = ready.exchange(front) & ~kFresh;
    return true;
  }
  const Slot& reading() const { return slots[static_cast<std::size_t>(front)]; }
};

LatencySummary summary_of(std::vector<double> v) {
  LatencySummary s;
  s.n = static_cast<std::int64_t>(v.size());
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) {
    return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
  };
  s.p50 = at(0.5);
  s.p99 = at(0.99);
  s.max = v.back();
  return s;
}

json summary_json(const std::vector<double>& v) {
  const LatencySummary s = summary_of(v);
  return {{"n", s.n}, {"p50", s.p50}, {"p99", s.p99}, {"max", s.max}};
}

}  // namespace

LatencySummary summarize(std::vector<double> samples_ms) {
  return summary_of(std::move(samples_ms));
}

struct Headset::Impl {
  HeadsetOptions o;
  Certificate cert;
  std::string token;
  std::unique_ptr<Server> server;

  // Eyes: from the cameras (found in wrap) or a synthetic pattern.
  std::atomic<int> left_cam{-1}, right_cam{-1};
  int eye_w = 0, eye_h = 0, cell = 4;
  bool synthetic = false;
  TripleBuffer frames;
  std::mutex wake_mutex;
  std::condition_variable wake;
  std::atomic<bool> running{true};

  // The video path to the page.
  std::mutex peer_mutex;
  std::unique_ptr<WebRtcPeer> peer;
  std::string video_mode = "none", video_codec, video_why = "no page yet";
  std::int64_t stream_start_ns = -1;

  // Poses from the page (server and data-channel threads) to the tick.
  std::mutex pose_mutex;
  static constexpr std::size_t kRing = 512;
  std::array<Incoming, kRing> ring{};
  std::size_t ring_head = 0, ring_count = 0;
  std::int64_t last_arrived_ns = 0;
  std::atomic<std::int64_t> poses_dropped{0};

  // The page's presence.
  std::atomic<bool> had_page{false};
  // A page has said hello on the socket now open: a socket alone (a probe, a page still
  // loading) has no video and no poses, so no latency summary goes out for it.
  std::atomic<bool> page_live{false};
  std::atomic<std::int64_t> closed_at_ns{0};

  // Timings.
  mutable std::mutex stats_mutex;
  static constexpr std::size_t kIds = 4096;
  std::array<std::int64_t, kIds> capture_id{}, capture_at{};
  // The WebRTC frames' RTP timestamps (90 kHz from the first frame's capture) -> capture time.
  static constexpr std::size_t kRtp = 512;
  std::array<std::uint32_t, kRtp> rtp_ts{};
  std::array<std::int64_t, kRtp> rtp_capture{};
  std::size_t rtp_next = 0;
  std::array<std::int64_t, kRtp> rtp_id{};
  std::uint32_t rtp_offset = 0;  // the page's RTP timestamps less ours (from anchors)
  bool rtp_anchored = false;
  std::int64_t rtp_anchor_mismatch = 0;
  std::int64_t first_capture_ns = 0, warmup_frames = 0;  // of the current stream
  std::vector<double> pose_latency, decoded_latency, drawn_latency, jpeg_ms;
  std::vector<double> pose_to_bus;  // filled by the tick: preallocated, try-locked
  std::vector<double> encode_kept;  // the encoder times of peers that have ended
  static constexpr std::size_t kBusSamples = 200000;          // 66 min at 50 Hz
  std::size_t mark_decoded = 0, mark_pose = 0, mark_bus = 0;  // the telemetry's window
  // The tick's own (the loop thread): the controller, the newest pose it polled.
  tp::TeleopController* loop_teleop = nullptr;
  bool polled = false;
  double polled_stamp_ms = 0;
  host::LcmTelemetry* telemetry = nullptr;  // the attached session's, under session_mutex
  std::vector<std::uint8_t> latency_bytes;  // publish_latency's, under session_mutex
  std::int64_t frames_sent = 0, frames_reported = 0, frames_unknown = 0, ids_backwards = 0;
  std::int64_t last_reported_id = -1, poses_websocket = 0, poses_channel = 0, bad_channel = 0;
  double offset_ms = 0, best_rtt_ms = -1, ping_offset_ms = 0;
  std::string clock_source = "none";
  std::array<std::int64_t, 16> ping_sent{};
  std::int64_t next_ping = 1;

  // The session the page looks at.
  std::mutex session_mutex;
  Session* session = nullptr;
  int episode = 0;

  struct TickSinkImpl;
  std::unique_ptr<TickSinkImpl> sink;
  std::thread video_thread, status_thread;
  std::mutex status_mutex;
  std::condition_variable status_wake;

  void on_message(const PageMessage& m, std::int64_t at, bool channel);
  // Ends the WebRTC peer, keeping its encoder times (peer_mutex held).
  void drop_peer() {
    if (!peer) return;
    const std::vector<double> e = peer->encode_ms();
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      encode_kept.insert(encode_kept.end(), e.begin(), e.end());
    }
    peer.reset();
  }
  void on_hello(const PageMessage& m);
  void push_pose(const tp::Message& m, std::int64_t at, bool channel);
  void start_peer(const std::string& codec);
  void video_main();
  void status_main();
  void send_frame(const std::uint8_t* rgb, std::int64_t id, std::int64_t capture_ns);
  json status_json();
  json timings_json();
  void publish_latency();
  double page_to_mono_ms(double page_ms) const { return page_ms - offset_ms; }
};

struct Headset::Impl::TickSinkImpl final : host::TickSink {
  static constexpr std::size_t kBusSamples = Impl::kBusSamples;
  explicit TickSinkImpl(Impl& m) : m_(m) {}
  void on_tick(const host::TickRecord& r) noexcept override {
    // After the tick's write: the newest pose it took, from the page's send to the bus.
    if (m_.polled && m_.loop_teleop && m_.loop_teleop->recording()) {
      m_.polled = false;
      std::unique_lock<std::mutex> lock(m_.stats_mutex, std::try_to_lock);
      if (lock.owns_lock() && m_.best_rtt_ms >= 0 && m_.pose_to_bus.size() < kBusSamples)
        m_.pose_to_bus.push_back(static_cast<double>(mono_ns()) / 1e6 -
                                 m_.page_to_mono_ms(m_.polled_stamp_ms));
    }
    eyes(r);
  }
  void eyes(const host::TickRecord& r) noexcept {
    const int l = m_.left_cam.load(), rc = m_.right_cam.load();
    if (m_.synthetic || l < 0 || rc < 0 ||
        r.frames.size() <= static_cast<std::size_t>(std::max(l, rc)))
      return;
    const hal::FrameView& a = r.frames[static_cast<std::size_t>(l)];
    const hal::FrameView& b = r.frames[static_cast<std::size_t>(rc)];
    if (!a.rgb || !b.rgb || a.width != m_.eye_w || b.width != m_.eye_w || a.height != m_.eye_h ||
        b.height != m_.eye_h)
      return;
    auto& slot = m_.frames.writing();
    const std::size_t row = static_cast<std::size_t>(m_.eye_w) * 3;
    for (int y = 0; y < m_.eye_h; ++y) {
      std::uint8_t* dst = slot.rgb.data() + static_cast<std::size_t>(y) * row * 2;
      std::memcpy(dst, a.rgb + static_cast<std::size_t>(y) * row, row);
      std::memcpy(dst + row, b.rgb + static_cast<std::size_t>(y) * row, row);
    }
    slot.id = r.tick;
    // The frame's age at this tick, on the loop's clock, taken off the monotonic now.
    slot.capture_ns = mono_ns() - std::max<std::int64_t>(0, r.now_ns - a.stamp_ns);
    m_.frames.publish();
    m_.wake.notify_one();
  }

 private:
  Impl& m_;
};

void Headset::Impl::push_pose(const tp::Message& m, std::int64_t at, bool channel) {
  {
    std::lock_guard<std::mutex> lock(pose_mutex);
    if (ring_count == kRing) {  // the tick has not taken any for 512 messages: keep the newest
      ring_head = (ring_head + 1) % kRing;
      --ring_count;
      ++poses_dropped;
    }
    ring[(ring_head + ring_count) % kRing] = {m, at};
    ++ring_count;
  }
  std::lock_guard<std::mutex> lock(stats_mutex);
  (channel ? poses_channel : poses_websocket)++;
  if (best_rtt_ms >= 0 && pose_latency.size() < 1'000'000)
    pose_latency.push_back(static_cast<double>(at) / 1e6 - page_to_mono_ms(m.stamp_ms));
}

void Headset::Impl::start_peer(const std::string& codec) {
  // Called with peer_mutex held.
  VideoOptions vo;
  vo.codec = codec;
  vo.eye_width = eye_w;
  vo.eye_height = eye_h;
  vo.fps = o.browser.fps;
  vo.bitrate_kbps = o.browser.bitrate_kbps;
  vo.address = o.browser.listen;
  WebRtcPeer::Callbacks cb;
  Server* srv = server.get();
  cb.signal = [srv](std::string text) { srv->send_text(std::move(text)); };
  cb.data = [this](std::string_view text, std::int64_t at) {
    std::string why;
    const auto m = parse_page_message(text, why);
    if (m && m->kind == PageKind::kPose) {
      push_pose(m->pose, at, true);
    } else {
      std::lock_guard<std::mutex> lock(stats_mutex);
      ++bad_channel;
    }
  };
  peer = std::make_unique<WebRtcPeer>(vo, std::move(cb));
  video_mode = "webrtc";
  video_codec = codec;
  video_why.clear();
  stream_start_ns = -1;
  std::lock_guard<std::mutex> s(stats_mutex);
  rtp_next = 0;
  rtp_anchored = false;
  first_capture_ns = 0;
}

void Headset::Impl::on_hello(const PageMessage& m) {
  had_page = true;  // a page, not just a socket: from now on its going away ends a session
  std::lock_guard<std::mutex> lock(peer_mutex);
  drop_peer();
  video_codec.clear();
  std::string codec;
  if (std::find(m.codecs.begin(), m.codecs.end(), o.browser.codec) != m.codecs.end())
    codec = o.browser.codec;
  else if (!m.codecs.empty())
    codec = m.codecs.front();
  if (eye_w <= 0) {
    video_mode = "none";
    video_why = "this session has no eye cameras (" +
                std::string(protocol::eye_camera(protocol::Side::kLeft)->name) + " / " +
                std::string(protocol::eye_camera(protocol::Side::kRight)->name) + ")";
  } else if (codec.empty()) {
    video_mode = "jpeg";
    video_why = "the page decodes neither H.264 nor VP8 over WebRTC";
  } else {
    try {
      start_peer(codec);
      // Said on the page: an operator who gets VP8 learns why (this browser has no H.264
      // decoder for WebRTC: Firefox without its OpenH264 plugin).
      if (codec != o.browser.codec)
        video_why = "this browser decodes no " +
                    std::string(o.browser.codec == "h264" ? "H.264" : "VP8") + " for WebRTC";
    } catch (const std::exception& e) {
      video_mode = "jpeg";
      video_why = e.what();
    }
  }
  json w = {{"type", "welcome"},
            {"video", video_mode},
            {"codec", video_codec},
            {"why", video_why},
            {"eye_width", eye_w},
            {"eye_height", eye_h},
            {"cell", cell},
            {"fps", o.browser.fps},
            // The ZED Mini's vertical field of view (sim/models/av_arm.xml, HD720): the page
            // sizes each eye's quad so the scene keeps its angular size.
            {"fovy_deg", 66.21}};
  server->send_text(w.dump());
  page_live = true;  // after its codec is set: a summary never sees a page without one
}

void Headset::Impl::on_message(const PageMessage& m, std::int64_t at, bool channel) {
  switch (m.kind) {
    case PageKind::kHello:
      on_hello(m);
      break;
    case PageKind::kPose:
      push_pose(m.pose, at, channel);
      break;
    case PageKind::kAnswer: {
      std::lock_guard<std::mutex> lock(peer_mutex);
      if (peer) peer->set_answer(m.sdp);
      break;
    }
    case PageKind::kIce: {
      std::lock_guard<std::mutex> lock(peer_mutex);
      if (peer) peer->add_ice(m.mline, m.candidate);
      break;
    }
    case PageKind::kPong: {
      std::lock_guard<std::mutex> lock(stats_mutex);
      const std::int64_t sent = ping_sent[static_cast<std::size_t>(m.ping) % ping_sent.size()];
      if (sent <= 0) break;
      const double rtt = static_cast<double>(at - sent) / 1e6;
      // The sample with the shortest round trip bounds the offset best (NTP's rule): the true
      // offset is within rtt / 2 of it.
      if (best_rtt_ms < 0 || rtt <= best_rtt_ms) {
        best_rtt_ms = rtt;
        ping_offset_ms = m.page_ms - (static_cast<double>(sent) / 1e6 + rtt / 2);
      }
      // The page's Unix time of the same instant gives the offset with no transit in it when
      // both clocks are this machine's (loopback); it is taken only where it lies within the
      // ping's bound, so a headset with another clock falls back to the ping's.
      double epoch_offset = 0;
      bool epoch_ok = false;
      if (m.epoch_ms > 0) {
        const double realtime_ms =
            static_cast<double>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                    std::chrono::system_clock::now().time_since_epoch())
                                    .count()) /
            1e6;
        const double mono_ms = static_cast<double>(mono_ns()) / 1e6;
        epoch_offset = m.page_ms - (m.epoch_ms - (realtime_ms - mono_ms));
        epoch_ok = std::abs(epoch_offset - ping_offset_ms) <= best_rtt_ms / 2 + 0.5;
      }
      offset_ms = epoch_ok ? epoch_offset : ping_offset_ms;
      clock_source = epoch_ok ? "same clock" : "ping";
      break;
    }
    case PageKind::kTimings: {
      std::lock_guard<std::mutex> lock(stats_mutex);
      auto add = [&](std::int64_t capture, const FrameTiming& f) {
        // The stream's first 2 s (ICE, the jitter buffer settling, the first key frame) are
        // counted apart: they say how a connection starts, not how it runs.
        if (capture - first_capture_ns < 2'000'000'000LL) {
          ++warmup_frames;
          return;
        }
        const double cap = static_cast<double>(capture) / 1e6;
        ++frames_reported;
        if (decoded_latency.size() < 1'000'000) {
          decoded_latency.push_back(page_to_mono_ms(f.decoded_ms) - cap);
          drawn_latency.push_back(page_to_mono_ms(f.drawn_ms) - cap);
        }
      };
      if (best_rtt_ms < 0) break;  // no clock yet
      for (const FrameTiming& f : m.frames) {
        const std::size_t k = static_cast<std::size_t>(f.id) % kIds;
        if (capture_id[k] != f.id || capture_at[k] == 0) {
          ++frames_unknown;
          continue;
        }
        if (f.id <= last_reported_id) ++ids_backwards;
        last_reported_id = f.id;
        add(capture_at[k], f);
      }
      const std::size_t have = std::min(rtp_next, kRtp);
      for (const auto& [rtp, id] : m.anchors) {
        for (std::size_t i = 0; i < have; ++i) {
          const std::size_t k = (rtp_next - 1 - i) % kRtp;
          if (rtp_id[k] != id) continue;
          const std::uint32_t offset = rtp - rtp_ts[k];
          // One base for the whole stream: a different one means a misread or a new stream.
          if (rtp_anchored && offset != rtp_offset) ++rtp_anchor_mismatch;
          rtp_offset = offset;
          rtp_anchored = true;
          break;
        }
      }
      for (const FrameTiming& f : m.rtp_frames) {
        // The frame sent with this timestamp (within a millisecond: 90 ticks).
        std::int64_t capture = 0;
        const std::uint32_t ours = static_cast<std::uint32_t>(f.id) - rtp_offset;
        for (std::size_t i = 0; rtp_anchored && i < have && !capture; ++i) {
          const std::size_t k = (rtp_next - 1 - i) % kRtp;
          const auto d = static_cast<std::int32_t>(rtp_ts[k] - ours);
          if (d > -90 && d < 90) capture = rtp_capture[k];
        }
        if (!capture) {
          ++frames_unknown;
          continue;
        }
        add(capture, f);
      }
      break;
    }
    case PageKind::kRequest: {
      std::lock_guard<std::mutex> lock(session_mutex);
      tp::TeleopController* c = session ? session->teleop() : nullptr;
      if (!c) break;
      if (m.request == "start") c->request_start();
      if (m.request == "stop") c->request_stop();
      if (m.request == "discard") c->request_discard();
      // Shared control with the leader arms: a pedal or key takes an arm, or hands it back.
      if (m.request == "take_left" || m.request == "take_right")
        c->request_take(m.request == "take_right" ? 1 : 0);
      if (m.request == "give_left" || m.request == "give_right")
        c->request_give(m.request == "give_right" ? 1 : 0);
      break;
    }
    case PageKind::kVideo: {
      std::lock_guard<std::mutex> lock(peer_mutex);
      if (m.mode == "jpeg") {
        drop_peer();
        video_mode = eye_w > 0 ? "jpeg" : "none";
        video_why = "WebRTC did not connect (the page asked for the fallback)";
        std::lock_guard<std::mutex> s(stats_mutex);
        first_capture_ns = 0;  // a new stream
      }
      break;
    }
  }
}

void Headset::Impl::send_frame(const std::uint8_t* rgb, std::int64_t id, std::int64_t capture_ns) {
  if (!server->connected()) return;
  std::unique_lock<std::mutex> lock(peer_mutex);
  const std::string mode = video_mode;
  if (mode == "none") return;
  {
    std::lock_guard<std::mutex> s(stats_mutex);
    if (first_capture_ns == 0) first_capture_ns = capture_ns;
    const std::size_t k = static_cast<std::size_t>(id) % kIds;
    capture_id[k] = id;
    capture_at[k] = capture_ns;
    ++frames_sent;
  }
  if (mode == "webrtc" && peer) {
    if (stream_start_ns < 0) stream_start_ns = capture_ns;
    {
      // Our RTP clock (90 kHz from the first frame); the payloader adds a random base, which
      // the page's anchors measure.
      std::lock_guard<std::mutex> s(stats_mutex);
      const std::size_t k = rtp_next++ % kRtp;
      rtp_ts[k] = static_cast<std::uint32_t>(
          static_cast<std::uint64_t>(capture_ns - stream_start_ns) * 9 / 100000);
      rtp_capture[k] = capture_ns;
      rtp_id[k] = id;
    }
    // RTP timestamps follow the capture clock (90 kHz from the first frame's capture).
    if (!peer->push(rgb, capture_ns - stream_start_ns)) {
      video_why = "WebRTC failed: " + peer->error() + "; JPEG over the WebSocket instead";
      video_mode = "jpeg";
      drop_peer();
    }
    return;
  }
  lock.unlock();
  // JPEG: at most one frame in flight (the server drops the next while one is written), at half
  // size above 640 px an eye: ~1 bit a pixel is all a WebSocket over Wi-Fi carries (A.6 item 4).
  const std::int64_t t0 = mono_ns();
  const cv::Mat sbs(eye_h, 2 * eye_w, CV_8UC3, const_cast<std::uint8_t*>(rgb));
  cv::Mat bgr;
  cv::cvtColor(sbs, bgr, cv::COLOR_RGB2BGR);
  if (eye_w > 640) cv::resize(bgr, bgr, cv::Size(eye_w, eye_h / 2), 0, 0, cv::INTER_AREA);
  std::vector<std::uint8_t> jpeg;
  cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 75});
  std::string msg = "AVJ1";
  for (int b = 0; b < 4; ++b)
    msg += static_cast<char>((static_cast<std::uint32_t>(id) >> (8 * b)) & 0xFF);
  msg.append(jpeg.begin(), jpeg.end());
  {
    std::lock_guard<std::mutex> s(stats_mutex);
    if (jpeg_ms.size() < 1'000'000) jpeg_ms.push_back(static_cast<double>(mono_ns() - t0) / 1e6);
  }
  server->send_binary(std::move(msg));
}

void Headset::Impl::video_main() {
  std::vector<std::uint8_t> out;
  // The synthetic eyes: a textured panorama that pans a little every frame (the encoder does
  // real motion search), at fps on absolute deadlines.
  std::vector<std::uint8_t> panorama;
  const int pan = 256;
  if (synthetic) {
    cv::Mat noise(eye_h, 2 * eye_w + pan, CV_8UC3);
    cv::RNG rng(17);  // fixed: the same pattern every run
    rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
    cv::GaussianBlur(noise, noise, cv::Size(0, 0), 6);
    cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
    panorama.assign(noise.data, noise.data + noise.total() * noise.elemSize());
  }
  const std::int64_t period = 1'000'000'000LL / std::max(1, o.browser.fps);
  std::int64_t next = mono_ns(), count = 0;
  while (running.load()) {
    std::int64_t id = 0, capture = 0;
    if (synthetic) {
      next += period;
      std::this_thread::sleep_until(
          std::chrono::steady_clock::time_point(std::chrono::nanoseconds(next)));
      if (!running.load()) break;
      const std::size_t row = static_cast<std::size_t>(2 * eye_w) * 3;
      out.resize(row * static_cast<std::size_t>(eye_h));
      const std::size_t shift = static_cast<std::size_t>(count % (2 * pan));
      const std::size_t off = (shift < pan ? shift : 2 * pan - shift) * 3;
      const std::size_t prow = static_cast<std::size_t>(2 * eye_w + pan) * 3;
      for (int y = 0; y < eye_h; ++y)
        std::memcpy(out.data() + static_cast<std::size_t>(y) * row,
                    panorama.data() + static_cast<std::size_t>(y) * prow + off, row);
      id = ++count;
      capture = mono_ns();
    } else {
      std::unique_lock<std::mutex> lock(wake_mutex);
      wake.wait_for(lock, std::chrono::milliseconds(100));
      lock.unlock();
      if (!frames.take()) continue;
      const auto& slot = frames.reading();
      out.assign(slot.rgb.begin(), slot.rgb.end());
      id = slot.id;
      capture = slot.capture_ns;
    }
    draw_code(out.data(), 2 * eye_w, eye_h, cell, id);
    send_frame(out.data(), id, capture);
  }
}

json Headset::Impl::timings_json() {
  std::vector<double> encode;
  {
    std::lock_guard<std::mutex> lock(peer_mutex);
    if (peer) encode = peer->encode_ms();
  }
  std::lock_guard<std::mutex> lock(stats_mutex);
  encode.insert(encode.end(), encode_kept.begin(), encode_kept.end());
  return {{"video",
           {{"frames_sent", frames_sent},
            {"frames_reported", frames_reported},
            {"frames_unknown", frames_unknown},
            {"ids_backwards", ids_backwards},
            {"rtp_anchor_mismatch", rtp_anchor_mismatch},
            {"warmup_frames", warmup_frames},
            {"capture_to_decoded_ms", summary_json(decoded_latency)},
            {"capture_to_drawn_ms", summary_json(drawn_latency)},
            {"encode_ms", summary_json(encode)},
            {"jpeg_encode_ms", summary_json(jpeg_ms)}}},
          {"pose",
           {{"websocket", poses_websocket},
            {"data_channel", poses_channel},
            {"bad_data_channel", bad_channel},
            {"dropped", poses_dropped.load()},
            {"sent_to_received_ms", summary_json(pose_latency)},
            {"sent_to_bus_ms", summary_json(pose_to_bus)}}},
          {"clock",
           {{"offset_ms", offset_ms},
            {"ping_offset_ms", ping_offset_ms},
            {"best_rtt_ms", best_rtt_ms},
            {"source", clock_source}}}};
}

json Headset::Impl::status_json() {
  json j = {{"type", "status"}};
  {
    std::lock_guard<std::mutex> lock(session_mutex);
    if (session && session->teleop()) {
      json t = teleop_status_json(session->teleop()->latest_status());
      t["stage"] = session->latest_stage();
      t["episode"] = episode;
      t["stale_ms"] = session->config().controller.teleop.stale_ms;
      t["stop_ms"] = session->config().controller.teleop.stop_ms;
      j["teleop"] = t;
    } else {
      j["teleop"] = nullptr;
    }
  }
  {
    std::lock_guard<std::mutex> lock(peer_mutex);
    j["video"] = {{"mode", video_mode},
                  {"codec", video_codec},
                  {"why", video_why},
                  {"ice", peer && peer->connected()},
                  {"channel", peer && peer->channel_open()}};
  }
  {
    std::lock_guard<std::mutex> lock(stats_mutex);
    const auto d = summary_of(decoded_latency), p = summary_of(pose_latency);
    j["latency"] = {{"capture_to_decoded_p50", d.p50},
                    {"pose_sent_to_received_p50", p.p50},
                    {"rtt_ms", best_rtt_ms}};
  }
  return j;
}

void Headset::Impl::publish_latency() {
  avaloha_lcm::teleop_latency_t t{};
  t.utime = std::chrono::duration_cast<std::chrono::microseconds>(
                std::chrono::system_clock::now().time_since_epoch())
                .count();
  {
    std::lock_guard<std::mutex> lock(peer_mutex);
    t.video = video_mode;
    t.codec = video_codec;
  }
  {
    std::lock_guard<std::mutex> lock(stats_mutex);
    auto window = [](const std::vector<double>& v, std::size_t& mark) {
      std::vector<double> w(v.begin() + static_cast<std::ptrdiff_t>(std::min(mark, v.size())),
                            v.end());
      mark = v.size();
      return summary_of(std::move(w));
    };
    const std::size_t drawn_mark = mark_decoded;
    std::size_t dm = drawn_mark;
    const auto d = window(decoded_latency, mark_decoded);
    const auto dr = window(drawn_latency, dm);
    const auto p = window(pose_latency, mark_pose);
    const auto b = window(pose_to_bus, mark_bus);
    t.frames = static_cast<std::int32_t>(d.n);
    t.capture_to_decoded_p50 = d.p50;
    t.capture_to_decoded_p99 = d.p99;
    t.capture_to_drawn_p50 = dr.p50;
    t.capture_to_drawn_p99 = dr.p99;
    t.poses = static_cast<std::int32_t>(p.n);
    t.pose_sent_to_received_p50 = p.p50;
    t.pose_sent_to_received_p99 = p.p99;
    t.pose_sent_to_bus_p50 = b.p50;
    t.pose_sent_to_bus_p99 = b.p99;
    t.rtt_ms = best_rtt_ms;
  }
  const int n = t.getEncodedSize();
  latency_bytes.resize(static_cast<std::size_t>(n));
  t.encode(latency_bytes.data(), 0, n);
  telemetry->publish_beside("TELEOP_LATENCY", latency_bytes.data(), n);
}

void Headset::Impl::status_main() {
  int n = 0;
  std::unique_lock<std::mutex> lock(status_mutex);
  while (!status_wake.wait_for(lock, std::chrono::milliseconds(100),
                               [&] { return !running.load(); })) {
    if (!server->connected()) continue;
    server->send_text(status_json().dump());
    if (n % 10 == 9) {
      std::lock_guard<std::mutex> s(session_mutex);  // attach() sets telemetry under it
      if (telemetry && page_live.load()) publish_latency();
    }
    // Five pings a second: the clock offset is the one of the shortest round trip of the page's
    // life, and a busy page answers some pings late (its main thread decodes and draws).
    if (++n % 2 == 1) {
      std::int64_t id;
      {
        std::lock_guard<std::mutex> s(stats_mutex);
        id = next_ping++;
        ping_sent[static_cast<std::size_t>(id) % ping_sent.size()] = mono_ns();
      }
      server->send_text(json({{"type", "ping"}, {"ping", id}}).dump());
    }
  }
}

Headset::Headset(HeadsetOptions options) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.o = std::move(options);
  m.token = m.o.token.empty() ? random_token() : m.o.token;
  const std::string dir =
      m.o.browser.cert_dir.empty() ? default_certificate_dir() : m.o.browser.cert_dir;
  const std::vector<std::string> lan = lan_addresses();
  m.cert = ensure_certificate(dir, lan);
  ServerOptions so;
  so.listen = m.o.browser.listen;
  so.port = m.o.browser.port;
  so.token = m.token;
  so.cert_file = m.cert.cert_file;
  so.key_file = m.cert.key_file;
  so.names = m.cert.names;
  Server::Handlers h;
  h.opened = [&m] {
    std::lock_guard<std::mutex> lock(m.stats_mutex);
    m.best_rtt_ms = -1;  // a new page: a new clock
    m.clock_source = "none";
  };
  h.closed = [&m] {
    m.closed_at_ns = mono_ns();
    m.page_live = false;
    std::lock_guard<std::mutex> lock(m.peer_mutex);
    m.drop_peer();
    m.video_mode = "none";
    m.video_why = "the page closed";
  };
  h.message = [&m](const PageMessage& msg, std::int64_t at) { m.on_message(msg, at, false); };
  m.server = std::make_unique<Server>(std::move(so), std::move(h));
  m.sink = std::make_unique<Impl::TickSinkImpl>(m);
  m.pose_to_bus.reserve(Impl::kBusSamples);
  if (m.o.browser.synthetic_width > 0) {
    m.synthetic = true;
    m.eye_w = m.o.browser.synthetic_width;
    m.eye_h = m.o.browser.synthetic_height;
    m.cell = code_cell(m.eye_w);
  }
  m.video_thread = std::thread([&m] { m.video_main(); });
  m.status_thread = std::thread([&m] { m.status_main(); });
}

Headset::~Headset() {
  Impl& m = *impl_;
  m.running = false;
  m.wake.notify_all();
  { std::lock_guard<std::mutex> lock(m.status_mutex); }
  m.status_wake.notify_all();
  if (m.video_thread.joinable()) m.video_thread.join();
  if (m.status_thread.joinable()) m.status_thread.join();
  {
    std::lock_guard<std::mutex> lock(m.peer_mutex);
    m.drop_peer();
  }
  m.server.reset();
}

std::vector<std::string> Headset::urls() const {
  const Impl& m = *impl_;
  std::vector<std::string> hosts;
  const std::string& l = m.o.browser.listen;
  if (l == "0.0.0.0" || l == "::") {
    hosts = lan_addresses();
    hosts.insert(hosts.begin(), "localhost");
  } else if (l == "127.0.0.1" || l == "::1") {
    hosts = {"localhost"};
  } else {
    hosts = {l};
  }
  std::vector<std::string> out;
  for (const auto& h : hosts)
    out.push_back("https://" + (h.find(':') != std::string::npos ? "[" + h + "]" : h) + ":" +
                  std::to_string(port()) + "/?token=" + m.token);
  return out;
}

int Headset::port() const noexcept {
  return impl_->server->port();
}
const std::string& Headset::certificate_fingerprint() const noexcept {
  return impl_->cert.sha256;
}
bool Headset::certificate_created() const noexcept {
  return impl_->cert.created;
}
std::string Headset::certificate_file() const {
  return impl_->cert.cert_file;
}

void Headset::attach(Session* session, int episode) {
  Impl& m = *impl_;
  {
    // The latencies go beside the loop's own telemetry, once a second: on its LCM, in its log.
    std::lock_guard<std::mutex> lock(m.session_mutex);
    m.session = session;
    m.episode = episode;
    m.telemetry = session ? session->telemetry() : nullptr;
  }
  m.loop_teleop = session ? session->teleop() : nullptr;
  m.polled = false;
  if (session) {
    // A new session's loop clock starts at 0, and poses queued between sessions are old.
    std::lock_guard<std::mutex> lock(m.pose_mutex);
    m.ring_head = m.ring_count = 0;
    m.last_arrived_ns = 0;
    std::lock_guard<std::mutex> s(m.stats_mutex);
    m.pose_latency.clear();
    m.decoded_latency.clear();
    m.drawn_latency.clear();
    m.jpeg_ms.clear();
    m.pose_to_bus.clear();
    m.encode_kept.clear();
    m.mark_decoded = m.mark_pose = m.mark_bus = 0;
    m.frames_sent = m.frames_reported = m.frames_unknown = m.ids_backwards = 0;
    m.warmup_frames = 0;
    m.poses_websocket = m.poses_channel = m.bad_channel = 0;
    m.last_reported_id = -1;
  }
}

bool Headset::poll(std::int64_t now_ns, tp::Message& out, std::int64_t& arrived_ns) noexcept {
  Impl& m = *impl_;
  std::unique_lock<std::mutex> lock(m.pose_mutex, std::try_to_lock);
  if (!lock.owns_lock() || m.ring_count == 0) return false;
  const Incoming& in = m.ring[m.ring_head];
  m.ring_head = (m.ring_head + 1) % Impl::kRing;
  --m.ring_count;
  out = in.message;
  // Its arrival on the loop's clock: now, less how long it has waited here.
  const std::int64_t waited = std::max<std::int64_t>(0, mono_ns() - in.received_ns);
  arrived_ns = std::clamp(now_ns - waited, m.last_arrived_ns, now_ns);
  m.last_arrived_ns = arrived_ns;
  m.polled = true;
  m.polled_stamp_ms = out.stamp_ms;
  return true;
}

bool Headset::ended() const noexcept {
  const Impl& m = *impl_;
  if (!m.had_page.load() || m.server->connected()) return false;
  return static_cast<double>(mono_ns() - m.closed_at_ns.load()) / 1e6 > m.o.stop_ms;
}

void Headset::wrap(Backend& backend) {
  Impl& m = *impl_;
  if (m.synthetic) return;
  int l = -1, r = -1;
  const auto left = protocol::eye_camera(protocol::Side::kLeft)->name;
  const auto right = protocol::eye_camera(protocol::Side::kRight)->name;
  for (std::size_t i = 0; i < backend.cameras.size(); ++i) {
    if (backend.cameras[i]->name() == left) l = static_cast<int>(i);
    if (backend.cameras[i]->name() == right) r = static_cast<int>(i);
  }
  if (l >= 0 && r >= 0) {
    const int w = backend.cameras[static_cast<std::size_t>(l)]->width();
    const int h = backend.cameras[static_cast<std::size_t>(l)]->height();
    if (w != m.eye_w || h != m.eye_h) {
      std::lock_guard<std::mutex> lock(m.peer_mutex);
      m.drop_peer();  // the page says hello again when its stream ends
      m.eye_w = w;
      m.eye_h = h;
      m.cell = code_cell(w);
      m.frames.resize(static_cast<std::size_t>(2 * w) * static_cast<std::size_t>(h) * 3);
      // A page that said hello before the eyes were known asks again.
      if (m.server->connected()) m.server->send_text(R"({"type":"reset"})");
    }
  }
  m.left_cam = l;
  m.right_cam = r;
}

void Headset::stopping() {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> s(m.session_mutex);
  if (m.telemetry) m.publish_latency();
}

host::TickSink* Headset::sink() {
  return impl_->sink.get();
}

void Headset::report(const host::Loop&, const std::string&, nlohmann::json& report) {
  report["browser"] = timings();
}

bool Headset::page_connected() const noexcept {
  return impl_->server->connected();
}
bool Headset::page_closed() const noexcept {
  return impl_->had_page.load() && !impl_->server->connected();
}

json Headset::timings() const {
  json j = impl_->timings_json();
  const ServerCounters c = impl_->server->counters();
  j["server"] = {{"pages", c.pages},
                 {"refused_token", c.refused_token},
                 {"refused_origin", c.refused_origin},
                 {"refused_busy", c.refused_busy},
                 {"accept_failures", c.accept_failures},
                 {"bad_messages", c.bad_messages},
                 {"last_refusal", impl_->server->last_refusal()}};
  return j;
}

}  // namespace avaloha::app::browser
