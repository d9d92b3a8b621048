// Publishes every tick as LCM messages (joint state, joint command, tick timing) from its own
// thread, fed through a bounded queue so the loop never waits on the network; optionally writes
// the same events to an LCM event log that lcm-logplayer replays.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "host/loop.hpp"
#include "host/spsc_cursor.hpp"

namespace lcm {
class LCM;
class LogFile;
}  // namespace lcm

namespace avaloha::host {

struct TelemetryConfig {
  // udpm://239.255.76.67:7667?ttl=0 keeps traffic on this machine; tests use memq://.
  std::string url = "udpm://239.255.76.67:7667?ttl=0";
  std::string prefix = "AVALOHA_";  // channels: <prefix>JOINT_STATE, _JOINT_COMMAND, _TICK_TIMING
  std::string log_path;             // empty: no log
  int queue_ticks = 256;
};

class LcmTelemetry final : public TickSink {
 public:
  // Throws std::runtime_error naming the URL or the log file when they cannot be opened, or
  // when the log file exists already (it is never overwritten).
  explicit LcmTelemetry(TelemetryConfig config);
  ~LcmTelemetry() override;
  LcmTelemetry(const LcmTelemetry&) = delete;
  LcmTelemetry& operator=(const LcmTelemetry&) = delete;

  void on_tick(const TickRecord& r) noexcept override;  // never waits; a full queue drops
  // Publishes what is queued and stops the thread; publish_beside still works (a front end's
  // last words land after the last tick).
  void drain();
  // drain(), then closes the log (the destructor does it too).
  void finish();

  // A message from another thread than the loop's (the headset's latency summary), already
  // encoded: published on the same LCM as the ticks and written to the same log, stamped with the
  // last published tick's time so that a replay keeps its place. Takes a lock: never call it from
  // the tick. False once finished (the log is closed) or when LCM refuses it.
  bool publish_beside(const char* name, const std::uint8_t* data, int size);

  lcm::LCM& lcm() noexcept { return *lcm_; }  // for subscribers sharing a memq:// instance
  std::string channel(const char* name) const { return config_.prefix + name; }
  std::int64_t published() const noexcept { return published_.load(); }
  std::int64_t dropped() const noexcept { return dropped_.load(); }

 private:
  void publisher_main();
  // Publishes and logs one encoded message; the caller holds out_mutex_.
  bool send_locked(const std::string& channel, const std::uint8_t* data, int size,
                   std::int64_t utime);

  TelemetryConfig config_;
  SpscCursor cursor_;  // over ring_
  std::unique_ptr<lcm::LCM> lcm_;
  std::mutex out_mutex_;  // the publisher thread and publish_beside share the LCM and the log
  std::unique_ptr<lcm::LogFile> log_;
  std::int64_t event_ = 0, last_utime_ = 0;
  bool finished_ = false;
  std::vector<TickRecord> ring_;
  std::atomic<std::int64_t> published_{0}, dropped_{0};
  std::thread publisher_;
};

}  // namespace avaloha::host
