// webrtcbin with an appsrc: the pipeline, its offer, the page's answer and candidates, the data
// channel. GStreamer's own threads call back into here; nothing here runs in the control tick.
#include "app/browser/webrtc.hpp"
#include "mono_clock.hpp"

#define GST_USE_UNSTABLE_API 1
#include <gst/app/gstappsrc.h>
#include <gst/gst.h>
#include <gst/sdp/sdp.h>
#include <gst/webrtc/webrtc.h>
#include <nice/agent.h>

#include <array>
#include <atomic>
#include <chrono>
#include <mutex>
#include <vector>

#include "app/run_config.hpp"

namespace avaloha::app::browser {

namespace {

void init_gstreamer() {
  static std::once_flag once;
  std::call_once(once, [] { gst_init(nullptr, nullptr); });
}

using detail::mono_ns;

std::string json_string(std::string_view s) {
  std::string out = "\"";
  for (const char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

// ICE where the server listens and nowhere else: UDP only (the page's candidates are UDP; ICE-
// TCP only opened listeners on every address), no UPnP port mapping (libnice asks the router by
// default), and host candidates from the one address when the server has one.
void restrict_ice(GstElement* webrtc, const std::string& address) {
  GObject* ice = nullptr;
  g_object_get(webrtc, "ice-agent", &ice, nullptr);
  if (!ice) return;
  g_object_set(ice, "ice-tcp", FALSE, nullptr);
  NiceAgent* agent = nullptr;
  if (g_object_class_find_property(G_OBJECT_GET_CLASS(ice), "agent"))
    g_object_get(ice, "agent", &agent, nullptr);
  if (agent) {
    g_object_set(agent, "upnp", FALSE, "ice-tcp", FALSE, nullptr);
    if (!address.empty() && address != "0.0.0.0" && address != "::") {
      NiceAddress a;
      nice_address_init(&a);
      if (nice_address_set_from_string(&a, address.c_str()))
        nice_agent_add_local_address(agent, &a);
    }
    g_object_unref(agent);
  }
  g_object_unref(ice);
}

}  // namespace

struct WebRtcPeer::Impl {
  VideoOptions options;
  Callbacks callbacks;
  GstElement* pipeline = nullptr;
  GstElement* webrtc = nullptr;
  GstElement* source = nullptr;
  GstWebRTCDataChannel* channel = nullptr;
  std::atomic<bool> open{false};
  mutable std::mutex mutex;
  std::string error;
  // Encode time per frame: a probe on each side of the encoder, matched in order (zerolatency:
  // one frame in, one out, none reordered; x264enc re-stamps its output, so PTS cannot match).
  std::array<std::int64_t, 64> entered{};
  std::uint64_t entered_in = 0, entered_out = 0;
  std::vector<double> encode_ms;

  static GstPadProbeReturn on_encoder_in(GstPad*, GstPadProbeInfo*, gpointer user) {
    auto* self = static_cast<Impl*>(user);
    std::lock_guard<std::mutex> lock(self->mutex);
    self->entered[self->entered_in++ % self->entered.size()] = mono_ns();
    if (self->entered_in - self->entered_out > self->entered.size())
      self->entered_out = self->entered_in - self->entered.size();
    return GST_PAD_PROBE_OK;
  }
  static GstPadProbeReturn on_encoder_out(GstPad*, GstPadProbeInfo*, gpointer user) {
    auto* self = static_cast<Impl*>(user);
    const std::int64_t now = mono_ns();
    std::lock_guard<std::mutex> lock(self->mutex);
    if (self->entered_out < self->entered_in) {
      const std::int64_t at = self->entered[self->entered_out++ % self->entered.size()];
      if (self->encode_ms.size() < 1'000'000)
        self->encode_ms.push_back(static_cast<double>(now - at) / 1e6);
    }
    return GST_PAD_PROBE_OK;
  }

  void fail(std::string why) {
    std::lock_guard<std::mutex> lock(mutex);
    if (error.empty()) error = std::move(why);
  }

  static void on_offer(GstPromise* promise, gpointer user) {
    auto* self = static_cast<Impl*>(user);
    const GstStructure* reply = gst_promise_get_reply(promise);
    GstWebRTCSessionDescription* offer = nullptr;
    if (reply)
      gst_structure_get(reply, "offer", GST_TYPE_WEBRTC_SESSION_DESCRIPTION, &offer, nullptr);
    gst_promise_unref(promise);
    if (!offer) {
      self->fail("webrtcbin made no offer");
      return;
    }
    g_signal_emit_by_name(self->webrtc, "set-local-description", offer, nullptr);
    gchar* text = gst_sdp_message_as_text(offer->sdp);
    self->callbacks.signal(std::string("{\"type\":\"offer\",\"sdp\":") + json_string(text) + "}");
    g_free(text);
    gst_webrtc_session_description_free(offer);
  }

  static void on_negotiation_needed(GstElement* element, gpointer user) {
    GstPromise* p = gst_promise_new_with_change_func(on_offer, user, nullptr);
    g_signal_emit_by_name(element, "create-offer", nullptr, p);
  }

  static void on_ice_candidate(GstElement*, guint mline, gchar* candidate, gpointer user) {
    auto* self = static_cast<Impl*>(user);
    self->callbacks.signal("{\"type\":\"ice\",\"mline\":" + std::to_string(mline) +
                           ",\"candidate\":" + json_string(candidate) + "}");
  }

  static void on_message_string(GstWebRTCDataChannel*, gchar* text, gpointer user) {
    const std::int64_t at = mono_ns();
    auto* self = static_cast<Impl*>(user);
    if (self->callbacks.data && text) self->callbacks.data(text, at);
  }
  static void on_open(GstWebRTCDataChannel*, gpointer user) {
    static_cast<Impl*>(user)->open = true;
  }
  static void on_close(GstWebRTCDataChannel*, gpointer user) {
    static_cast<Impl*>(user)->open = false;
  }
};

std::string WebRtcPeer::missing_elements(const std::string& codec) {
  init_gstreamer();
  struct Need {
    const char* element;
    const char* package;
  };
  const Need needs[] = {
      {"webrtcbin", "gstreamer1.0-plugins-bad"},
      {"nicesrc", "gstreamer1.0-nice"},
      {"dtlssrtpenc", "gstreamer1.0-plugins-bad"},
      {"sctpenc", "gstreamer1.0-plugins-bad"},
      {"appsrc", "gstreamer1.0-plugins-base"},
      {"videoconvert", "gstreamer1.0-plugins-base"},
      {codec == "vp8" ? "vp8enc" : "x264enc",
       codec == "vp8" ? "gstreamer1.0-plugins-good" : "gstreamer1.0-plugins-ugly"},
      {codec == "vp8" ? "rtpvp8pay" : "rtph264pay", "gstreamer1.0-plugins-good"}};
  std::string missing;
  for (const Need& n : needs) {
    GstElementFactory* f = gst_element_factory_find(n.element);
    if (f) {
      gst_object_unref(f);
      continue;
    }
    missing += (missing.empty() ? "" : ", ") + std::string(n.element) + " (" + n.package + ")";
  }
  return missing;
}

std::string WebRtcPeer::encoder_description(const VideoOptions& o) {
  const int gop = std::max(1, o.fps * 2);
  if (o.codec == "vp8")
    return "vp8enc name=enc deadline=1 cpu-used=16 threads=2 end-usage=cbr lag-in-frames=0 "
           "error-resilient=partitions keyframe-max-dist=" +
           std::to_string(gop) + " target-bitrate=" + std::to_string(o.bitrate_kbps * 1000) +
           " ! rtpvp8pay picture-id-mode=15-bit mtu=1200 ! "
           "application/x-rtp,media=video,encoding-name=VP8,payload=97,clock-rate=90000";
  // ultrafast + zerolatency: no B-frames, no lookahead, one frame in, one frame out. One slice
  // a frame: zerolatency's sliced threads cut each frame in as many slices as threads, and
  // OpenH264 (Firefox's WebRTC H.264 decoder) decoded none of those (0 of 30; 30 of 30 in one
  // slice). One thread: frame threads hold each frame until the next comes (the headset bench's
  // encoder time went from 14-19 to 37 ms a frame at 30 fps); one thread costs a few ms of
  // encoding instead (9.6 against 7.6 ms sliced at 2x1280x720, median of five rounds).
  return "x264enc name=enc tune=zerolatency speed-preset=ultrafast threads=1 sliced-threads=false "
         "key-int-max=" +
         std::to_string(gop) + " bitrate=" + std::to_string(o.bitrate_kbps) +
         " ! video/x-h264,profile=constrained-baseline ! rtph264pay config-interval=-1 "
         "aggregate-mode=zero-latency mtu=1200 ! "
         "application/x-rtp,media=video,encoding-name=H264,payload=96,clock-rate=90000";
}

std::string WebRtcPeer::gathering_state() const {
  GstWebRTCICEGatheringState s = GST_WEBRTC_ICE_GATHERING_STATE_NEW;
  g_object_get(impl_->webrtc, "ice-gathering-state", &s, nullptr);
  switch (s) {
    case GST_WEBRTC_ICE_GATHERING_STATE_NEW:
      return "new";
    case GST_WEBRTC_ICE_GATHERING_STATE_GATHERING:
      return "gathering";
    case GST_WEBRTC_ICE_GATHERING_STATE_COMPLETE:
      return "complete";
  }
  return "unknown";
}

WebRtcPeer::WebRtcPeer(const VideoOptions& o, Callbacks callbacks)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.options = o;
  m.callbacks = std::move(callbacks);
  if (const std::string missing = missing_elements(o.codec); !missing.empty())
    throw ConfigError("teleop video: GStreamer elements missing: " + missing +
                      "; install those packages (bash tools/bootstrap.sh deps)");
  const int w = 2 * o.eye_width, h = o.eye_height;
  const std::string description =
      "appsrc name=eyes is-live=true format=time do-timestamp=false block=false "
      "caps=video/x-raw,format=RGB,width=" +
      std::to_string(w) + ",height=" + std::to_string(h) + ",framerate=" + std::to_string(o.fps) +
      "/1 ! queue max-size-buffers=1 leaky=downstream ! "
      "videoconvert n-threads=2 ! video/x-raw,format=I420 ! " +
      encoder_description(o) + " ! webrtcbin name=peer bundle-policy=max-bundle latency=0";
  GError* err = nullptr;
  m.pipeline = gst_parse_launch(description.c_str(), &err);
  if (!m.pipeline || err) {
    const std::string why = err ? err->message : "unknown";
    if (err) g_error_free(err);
    if (m.pipeline) gst_object_unref(m.pipeline);
    m.pipeline = nullptr;
    throw ConfigError("teleop video: the GStreamer pipeline does not build: " + why);
  }
  m.webrtc = gst_bin_get_by_name(GST_BIN(m.pipeline), "peer");
  if (GstElement* enc = gst_bin_get_by_name(GST_BIN(m.pipeline), "enc")) {
    GstPad* in = gst_element_get_static_pad(enc, "sink");
    GstPad* out = gst_element_get_static_pad(enc, "src");
    gst_pad_add_probe(in, GST_PAD_PROBE_TYPE_BUFFER, Impl::on_encoder_in, &m, nullptr);
    gst_pad_add_probe(out, GST_PAD_PROBE_TYPE_BUFFER, Impl::on_encoder_out, &m, nullptr);
    gst_object_unref(in);
    gst_object_unref(out);
    gst_object_unref(enc);
  }
  restrict_ice(m.webrtc, o.address);
  m.source = gst_bin_get_by_name(GST_BIN(m.pipeline), "eyes");
  g_signal_connect(m.webrtc, "on-negotiation-needed", G_CALLBACK(Impl::on_negotiation_needed), &m);
  g_signal_connect(m.webrtc, "on-ice-candidate", G_CALLBACK(Impl::on_ice_candidate), &m);
  gst_element_set_state(m.pipeline, GST_STATE_READY);
  // The robot only sends video; the page only sends poses.
  GstWebRTCRTPTransceiver* tr = nullptr;
  g_signal_emit_by_name(m.webrtc, "get-transceiver", 0, &tr);
  if (tr) {
    g_object_set(tr, "direction", GST_WEBRTC_RTP_TRANSCEIVER_DIRECTION_SENDONLY, nullptr);
    gst_object_unref(tr);
  }
  GstStructure* opts = gst_structure_new("application/data-channel", "ordered", G_TYPE_BOOLEAN,
                                         FALSE, "max-retransmits", G_TYPE_INT, 0, nullptr);
  g_signal_emit_by_name(m.webrtc, "create-data-channel", "poses", opts, &m.channel);
  gst_structure_free(opts);
  if (m.channel) {
    g_signal_connect(m.channel, "on-message-string", G_CALLBACK(Impl::on_message_string), &m);
    g_signal_connect(m.channel, "on-open", G_CALLBACK(Impl::on_open), &m);
    g_signal_connect(m.channel, "on-close", G_CALLBACK(Impl::on_close), &m);
  }
  if (gst_element_set_state(m.pipeline, GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE)
    m.fail("the pipeline would not start");
}

WebRtcPeer::~WebRtcPeer() {
  Impl& m = *impl_;
  if (m.pipeline) gst_element_set_state(m.pipeline, GST_STATE_NULL);
  if (m.channel) g_object_unref(m.channel);
  if (m.source) gst_object_unref(m.source);
  if (m.webrtc) gst_object_unref(m.webrtc);
  if (m.pipeline) gst_object_unref(m.pipeline);
}

void WebRtcPeer::set_answer(const std::string& sdp) {
  GstSDPMessage* msg = nullptr;
  gst_sdp_message_new(&msg);
  if (gst_sdp_message_parse_buffer(reinterpret_cast<const guint8*>(sdp.data()),
                                   static_cast<guint>(sdp.size()), msg) != GST_SDP_OK) {
    gst_sdp_message_free(msg);
    impl_->fail("the page's answer is not SDP");
    return;
  }
  GstWebRTCSessionDescription* d =
      gst_webrtc_session_description_new(GST_WEBRTC_SDP_TYPE_ANSWER, msg);
  g_signal_emit_by_name(impl_->webrtc, "set-remote-description", d, nullptr);
  gst_webrtc_session_description_free(d);
}

void WebRtcPeer::add_ice(int mline, const std::string& candidate) {
  if (candidate.empty()) return;  // end of candidates
  g_signal_emit_by_name(impl_->webrtc, "add-ice-candidate", static_cast<guint>(mline),
                        candidate.c_str());
}

bool WebRtcPeer::push(const std::uint8_t* rgb, std::int64_t pts_ns) {
  Impl& m = *impl_;
  GstBus* bus = gst_element_get_bus(m.pipeline);
  while (GstMessage* msg = gst_bus_pop_filtered(bus, GST_MESSAGE_ERROR)) {
    GError* err = nullptr;
    gst_message_parse_error(msg, &err, nullptr);
    m.fail(std::string("GStreamer: ") + (err ? err->message : "error"));
    if (err) g_error_free(err);
    gst_message_unref(msg);
  }
  gst_object_unref(bus);
  if (!error().empty()) return false;
  const gsize bytes = static_cast<gsize>(2 * m.options.eye_width) * m.options.eye_height * 3;
  GstBuffer* b = gst_buffer_new_allocate(nullptr, bytes, nullptr);
  gst_buffer_fill(b, 0, rgb, bytes);
  GST_BUFFER_PTS(b) = static_cast<GstClockTime>(pts_ns);
  GST_BUFFER_DURATION(b) = static_cast<GstClockTime>(1'000'000'000LL / std::max(1, m.options.fps));
  return gst_app_src_push_buffer(GST_APP_SRC(m.source), b) == GST_FLOW_OK;
}

bool WebRtcPeer::connected() const noexcept {
  GstWebRTCICEConnectionState s = GST_WEBRTC_ICE_CONNECTION_STATE_NEW;
  g_object_get(impl_->webrtc, "ice-connection-state", &s, nullptr);
  return s == GST_WEBRTC_ICE_CONNECTION_STATE_CONNECTED ||
         s == GST_WEBRTC_ICE_CONNECTION_STATE_COMPLETED;
}
bool WebRtcPeer::channel_open() const noexcept {
  return impl_->open.load();
}
std::string WebRtcPeer::error() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->error;
}
std::vector<double> WebRtcPeer::encode_ms() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->encode_ms;
}
const VideoOptions& WebRtcPeer::options() const noexcept {
  return impl_->options;
}

}  // namespace avaloha::app::browser
