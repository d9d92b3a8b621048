// The headset as a teleop front end: serves the page (server.hpp), takes its poses as the
// session's teleop source, sends it the two eyes (WebRTC, or JPEG over the WebSocket as the
// fallback) and the session's status, and measures every stage of both directions.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/run_config.hpp"
#include "app/session.hpp"
#include "host/teleop.hpp"

namespace avaloha::app::browser {

struct HeadsetOptions {
  BrowserConfig browser;
  std::string token;      // empty: a random one
  double stop_ms = 1500;  // a page gone this long ends a session that waits for its start
};

// Percentiles of a latency sample, in ms.
struct LatencySummary {
  std::int64_t n = 0;
  double p50 = 0, p99 = 0, max = 0;
};

class Headset final : public host::teleop::Source, public SessionHooks {
 public:
  // Makes or loads the certificate, binds the port, starts the video thread. Throws ConfigError.
  explicit Headset(HeadsetOptions options);
  ~Headset() override;
  Headset(const Headset&) = delete;
  Headset& operator=(const Headset&) = delete;

  // What the operator opens, one per address the page can be reached at (loopback first).
  std::vector<std::string> urls() const;
  int port() const noexcept;
  const std::string& certificate_fingerprint() const noexcept;
  bool certificate_created() const noexcept;
  std::string certificate_file() const;

  // The session whose status the page shows and whose controller takes the page's requests;
  // nullptr between sessions. `episode` is shown as the episode number.
  void attach(Session* session, int episode);

  // host::teleop::Source: the page's pose messages, oldest first, with their arrival on the
  // loop's clock. Bounded and allocation-free (a try-lock: a busy tick takes them next tick).
  bool poll(std::int64_t now_ns, host::teleop::Message& out,
            std::int64_t& arrived_ns) noexcept override;
  // A page that was there and has been gone for stop_ms: a session waiting for its start ends.
  bool ended() const noexcept override;
  bool live() const noexcept override { return true; }

  // SessionHooks: finds the eye cameras, feeds them to the video thread, reports the timings.
  void wrap(Backend& backend) override;
  host::TickSink* sink() override;
  void report(const host::Loop& loop, const std::string& controller,
              nlohmann::json& report) override;
  void stopping() override;  // publishes the last window of latencies

  bool page_connected() const noexcept;
  // A page was connected and is not now (ended() waits stop_ms more).
  bool page_closed() const noexcept;
  // The timings so far, as the report's "browser" section.
  nlohmann::json timings() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

LatencySummary summarize(std::vector<double> samples_ms);

}  // namespace avaloha::app::browser
