// LCM telemetry: encode and publish on the publisher thread, log with lcm::LogFile.
#include "host/lcm_telemetry.hpp"

#include <cstdio>

#include <algorithm>
#include <avaloha_lcm/joint_command_t.hpp>
#include <avaloha_lcm/joint_state_t.hpp>
#include <avaloha_lcm/tick_timing_t.hpp>
#include <filesystem>
#include <lcm/lcm-cpp.hpp>
#include <stdexcept>

namespace avaloha::host {

LcmTelemetry::LcmTelemetry(TelemetryConfig config)
    : config_(std::move(config)),
      cursor_(static_cast<std::uint64_t>(std::max(2, config_.queue_ticks))) {
  lcm_ = std::make_unique<lcm::LCM>(config_.url);
  if (!lcm_->good())
    throw std::runtime_error("telemetry: LCM cannot open '" + config_.url +
                             "' (udpm:// needs a multicast route, e.g. `ip route add 224.0.0.0/4 "
                             "dev lo`; memq:// always works in-process)");
  if (!config_.log_path.empty()) {
    // As an episode: a recorded log is never overwritten ("w" would truncate it).
    std::error_code ec;
    if (std::filesystem::exists(config_.log_path, ec))
      throw std::runtime_error("telemetry: the LCM log " + config_.log_path +
                               " already exists; a recorded log is never overwritten: choose "
                               "another name or put {n} in a run config's 'log' (one per run)");
    log_ = std::make_unique<lcm::LogFile>(config_.log_path, "w");
    if (!log_->good())
      throw std::runtime_error("telemetry: cannot write the LCM log " + config_.log_path);
  }
  ring_.resize(static_cast<std::size_t>(std::max(2, config_.queue_ticks)));
  publisher_ = std::thread([this] { publisher_main(); });
}

LcmTelemetry::~LcmTelemetry() {
  finish();
}

void LcmTelemetry::on_tick(const TickRecord& r) noexcept {
  const std::uint64_t t = cursor_.next();
  if (cursor_.closed() || cursor_.full()) {
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  ring_[t % ring_.size()] = r;
  ring_[t % ring_.size()].frames = {};  // images are not telemetry
  cursor_.publish();
}

void LcmTelemetry::drain() {
  if (!publisher_.joinable()) return;
  cursor_.close();
  publisher_.join();
}

void LcmTelemetry::finish() {
  drain();
  std::lock_guard<std::mutex> lock(out_mutex_);
  if (finished_) return;
  finished_ = true;
  if (log_) log_.reset();  // closes and flushes the log
}

bool LcmTelemetry::send_locked(const std::string& ch, const std::uint8_t* data, int size,
                               std::int64_t utime) {
  const bool sent = lcm_->publish(ch, data, static_cast<unsigned>(size)) == 0;
  if (log_) {
    lcm::LogEvent e{};
    e.eventnum = event_++;
    e.timestamp = utime;
    e.channel = ch;
    e.datalen = size;
    e.data = const_cast<std::uint8_t*>(data);  // LogEvent's field is not const; it is only read
    log_->writeEvent(&e);
  }
  return sent;
}

bool LcmTelemetry::publish_beside(const char* name, const std::uint8_t* data, int size) {
  const std::string ch = channel(name);
  std::lock_guard<std::mutex> lock(out_mutex_);
  if (finished_) return false;
  return send_locked(ch, data, size, last_utime_);
}

void LcmTelemetry::publisher_main() {
  avaloha_lcm::joint_state_t state{};
  avaloha_lcm::joint_command_t command{};
  avaloha_lcm::tick_timing_t timing{};
  const std::string ch_state = channel("JOINT_STATE"), ch_command = channel("JOINT_COMMAND"),
                    ch_timing = channel("TICK_TIMING");
  std::vector<std::uint8_t> buf(8192);
  auto send = [&](const std::string& ch, const auto& msg, std::int64_t utime) {
    const int n = msg.getEncodedSize();
    if (static_cast<std::size_t>(n) > buf.size()) buf.resize(static_cast<std::size_t>(n));
    msg.encode(buf.data(), 0, n);
    std::lock_guard<std::mutex> lock(out_mutex_);  // uncontended but for publish_beside's
    last_utime_ = utime;
    send_locked(ch, buf.data(), n, utime);
  };
  std::uint64_t h = 0;
  while (cursor_.wait(h)) {
    const TickRecord& r = ring_[h % ring_.size()];
    const std::int64_t utime = r.now_ns / 1000;
    state.utime = command.utime = timing.utime = utime;
    state.tick = command.tick = timing.tick = r.tick;
    state.num_joints = command.num_joints = r.joints;
    for (int k = 0; k < kMaxJoints; ++k) {
      const bool used = k < r.joints;
      state.position[k] = used ? r.position[k] : 0.0;
      state.velocity[k] = used ? r.velocity[k] : 0.0;
      command.target[k] = used ? r.command[k] : 0.0;
    }
    state.num_arms = command.num_arms = r.arms;
    for (int a = 0; a < kMaxArms; ++a) {
      state.read_status[a] = static_cast<std::int8_t>(r.read_status[a]);
      command.operated[a] = static_cast<std::int8_t>(r.operated[a]);
    }
    timing.read_ns = r.stage_ns[0];
    timing.cameras_ns = r.stage_ns[1];
    timing.decide_ns = r.stage_ns[2];
    timing.ik_ns = r.stage_ns[3];
    timing.safety_ns = r.stage_ns[4];
    timing.write_ns = r.stage_ns[5];
    timing.overruns = r.overruns;
    timing.skipped_ticks = r.skipped_ticks;
    timing.stale_reads = r.stale_reads;
    cursor_.release(h);  // the record is copied out
    send(ch_state, state, utime);
    send(ch_command, command, utime);
    send(ch_timing, timing, utime);
    if (log_) {
      // Each tick reaches the file when it is published: a killed run keeps its log up to it.
      std::lock_guard<std::mutex> lock(out_mutex_);
      if (log_) std::fflush(log_->getFilePtr());
    }
    published_.fetch_add(1);
  }
}

}  // namespace avaloha::host
