// The WebRTC peer from outside: its H.264 stream decoded by OpenH264 (the decoder Firefox uses
// for WebRTC H.264), and the sockets its ICE agent opens, read from the kernel's own tables.
#include <gst/app/gstappsink.h>
#include <gst/app/gstappsrc.h>
#include <gst/gst.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "app/browser/webrtc.hpp"

namespace fs = std::filesystem;
using avaloha::app::browser::VideoOptions;
using avaloha::app::browser::WebRtcPeer;

namespace {

// The side-by-side test picture of frame k: a bar that moves, so no two frames are alike.
std::vector<std::uint8_t> picture(int w, int h, int k) {
  std::vector<std::uint8_t> rgb(static_cast<std::size_t>(w * h * 3));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      std::uint8_t* p = &rgb[static_cast<std::size_t>((y * w + x) * 3)];
      const bool bar = ((x + 4 * k) / 16) % 2 == 0;
      p[0] = static_cast<std::uint8_t>(bar ? 220 : (x * 255) / w);
      p[1] = static_cast<std::uint8_t>((y * 255) / h);
      p[2] = static_cast<std::uint8_t>((k * 7) % 256);
    }
  return rgb;
}

TEST(WebRtcPeer, TheH264StreamDecodesFrameForFrameInOpenH264) {
  gst_init(nullptr, nullptr);
  if (GstElementFactory* f = gst_element_factory_find("openh264dec"))
    gst_object_unref(f);
  else
    FAIL() << "this test needs openh264dec (gstreamer1.0-plugins-bad with libopenh264-7)";
  VideoOptions o;
  o.eye_width = 320;
  o.eye_height = 240;
  o.fps = 30;
  o.bitrate_kbps = 1500;
  const int w = 2 * o.eye_width, h = o.eye_height, frames = 60;
  // The peer's own encoder and payloader, then what a receiver does: depayload and decode.
  const std::string description =
      "appsrc name=src format=time caps=video/x-raw,format=RGB,width=" + std::to_string(w) +
      ",height=" + std::to_string(h) +
      ",framerate=30/1 ! videoconvert ! video/x-raw,format=I420 ! " +
      WebRtcPeer::encoder_description(o) +
      " ! rtph264depay ! h264parse ! openh264dec ! appsink name=sink sync=false";
  GError* err = nullptr;
  GstElement* pipeline = gst_parse_launch(description.c_str(), &err);
  ASSERT_TRUE(pipeline && !err) << (err ? err->message : "no pipeline");
  GstElement* src = gst_bin_get_by_name(GST_BIN(pipeline), "src");
  GstElement* sink = gst_bin_get_by_name(GST_BIN(pipeline), "sink");
  ASSERT_NE(gst_element_set_state(pipeline, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
  for (int k = 0; k < frames; ++k) {
    const auto rgb = picture(w, h, k);
    GstBuffer* b = gst_buffer_new_allocate(nullptr, rgb.size(), nullptr);
    gst_buffer_fill(b, 0, rgb.data(), rgb.size());
    GST_BUFFER_PTS(b) = static_cast<GstClockTime>(k) * GST_SECOND / 30;
    GST_BUFFER_DURATION(b) = GST_SECOND / 30;
    ASSERT_EQ(gst_app_src_push_buffer(GST_APP_SRC(src), b), GST_FLOW_OK);
  }
  gst_app_src_end_of_stream(GST_APP_SRC(src));
  int decoded = 0;
  // Every sample up to the end of the stream (bounded: a stuck pipeline fails, not hangs).
  while (GstSample* s = gst_app_sink_try_pull_sample(GST_APP_SINK(sink), 60 * GST_SECOND)) {
    ++decoded;
    gst_sample_unref(s);
  }
  EXPECT_TRUE(gst_app_sink_is_eos(GST_APP_SINK(sink)));
  EXPECT_EQ(decoded, frames) << "of " << frames << " frames, OpenH264 gave back " << decoded;
  gst_element_set_state(pipeline, GST_STATE_NULL);
  gst_object_unref(src);
  gst_object_unref(sink);
  gst_object_unref(pipeline);
}

// This process's inet sockets, from /proc/net: "udp 127.0.0.1:40000" or "tcp-listen ...".
std::vector<std::string> own_sockets() {
  std::set<std::string> inodes;
  for (const auto& e : fs::directory_iterator("/proc/self/fd")) {
    std::error_code ec;
    const std::string t = fs::read_symlink(e.path(), ec).string();
    if (t.rfind("socket:[", 0) == 0) inodes.insert(t.substr(8, t.size() - 9));
  }
  std::vector<std::string> out;
  for (const char* table : {"tcp", "tcp6", "udp", "udp6"}) {
    std::ifstream in(std::string("/proc/net/") + table);
    std::string line;
    std::getline(in, line);  // the header
    while (std::getline(in, line)) {
      std::istringstream f(line);
      std::string slot, local, remote, state, queues, timer, retr, uid, timeout, inode;
      f >> slot >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >> inode;
      if (!inodes.count(inode)) continue;
      // Address and port in hex, the address in the kernel's byte order (IPv4: little-endian).
      const auto colon = local.find(':');
      const std::string hex = local.substr(0, colon);
      const int port = std::stoi(local.substr(colon + 1), nullptr, 16);
      std::string address;
      if (hex.size() == 8) {
        const auto v = static_cast<std::uint32_t>(std::stoul(hex, nullptr, 16));
        address = std::to_string(v & 0xff) + "." + std::to_string((v >> 8) & 0xff) + "." +
                  std::to_string((v >> 16) & 0xff) + "." + std::to_string(v >> 24);
      } else {
        address = "[" + hex + "]";
      }
      const std::string kind = std::string(table).substr(0, 3);
      out.push_back(kind + (kind == "tcp" && state == "0A" ? "-listen " : " ") + address + ":" +
                    std::to_string(port));
    }
  }
  return out;
}

TEST(WebRtcPeer, ItsIceGathersOnTheServersAddressOnlyWithUdpAndNoUpnp) {
  VideoOptions o;
  o.eye_width = 160;
  o.eye_height = 120;
  o.address = "127.0.0.1";
  std::mutex mutex;
  std::condition_variable wake;
  std::vector<std::string> candidates;
  bool offered = false;
  WebRtcPeer::Callbacks cb;
  cb.signal = [&](std::string text) {
    const auto j = nlohmann::json::parse(text);
    std::lock_guard<std::mutex> lock(mutex);
    if (j["type"] == "ice") candidates.push_back(j["candidate"]);
    if (j["type"] == "offer") offered = true;
    wake.notify_all();
  };
  cb.data = [](std::string_view, std::int64_t) {};
  WebRtcPeer peer(o, cb);
  // The offer comes once the stream's caps reach webrtcbin, with the first frames; gathering
  // then ends on its own once every allowed address has been tried (bounded, not timed).
  const auto rgb = picture(2 * o.eye_width, o.eye_height, 0);
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  for (std::int64_t k = 0; std::chrono::steady_clock::now() < until; ++k) {
    ASSERT_TRUE(peer.push(rgb.data(), k * 33'333'333)) << peer.error();
    std::unique_lock<std::mutex> lock(mutex);
    if (offered && peer.gathering_state() == "complete") break;
    wake.wait_for(lock, std::chrono::milliseconds(33));
  }
  ASSERT_TRUE(offered) << "no offer in 30 s";
  ASSERT_EQ(peer.gathering_state(), "complete");
  std::lock_guard<std::mutex> lock(mutex);
  ASSERT_FALSE(candidates.empty()) << "no candidate on 127.0.0.1";
  for (const std::string& c : candidates) {
    // "candidate:1 1 UDP 2015363327 127.0.0.1 46243 typ host"
    std::istringstream f(c);
    std::string foundation, component, transport, priority, address;
    f >> foundation >> component >> transport >> priority >> address;
    EXPECT_EQ(transport, "UDP") << c;
    EXPECT_EQ(address, "127.0.0.1") << c;
  }
  const std::vector<std::string> sockets = own_sockets();
  EXPECT_FALSE(sockets.empty());
  for (const std::string& s : sockets) {
    EXPECT_EQ(s.rfind("udp 127.0.0.1:", 0), 0u)
        << s << " (every socket of this process: " << nlohmann::json(sockets).dump() << ")";
    EXPECT_EQ(s.find(":1900"), std::string::npos) << s << ": UPnP discovery";
  }
}

}  // namespace
