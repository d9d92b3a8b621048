// Dynamixel bus driver: one sync write + one (fast) sync read per tick for a whole arm,
// per-servo results, link errors kept apart from servo errors, no allocation per transaction.
#pragma once

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "hal/serial_port.hpp"
#include "protocol/fast_reply.hpp"
#include "protocol/packet.hpp"
#include "protocol/parser.hpp"

namespace avaloha::hal {

// What happened on the wire for one servo. Servo-reported errors are in ServoReply::error.
enum class LinkStatus : std::uint8_t {
  kOk,
  kTimeout,       // no reply before the deadline
  kCorrupt,       // bytes arrived but no valid packet (bad CRC, truncated, bad stuffing)
  kPortLost,      // the device vanished
  kTxFail,        // the request could not be written
  kNotAttempted,  // the bus was down before this transaction
};
const char* link_status_name(LinkStatus s) noexcept;

struct ServoReply {
  std::uint8_t id = 0;
  LinkStatus link = LinkStatus::kNotAttempted;
  std::uint8_t error = 0;              // the status packet's Error byte
  std::span<const std::uint8_t> data;  // register bytes; valid until the next transaction

  bool link_ok() const noexcept { return link == LinkStatus::kOk; }
  // The servo answered but refused or failed the instruction (range, access, ...).
  bool servo_error() const noexcept { return link_ok() && (error & 0x7F) != 0; }
  // Hardware fault flagged (overload, overheating, ...): read Hardware Error Status (70).
  bool alert() const noexcept { return link_ok() && (error & protocol::kAlertBit) != 0; }
  bool ok() const noexcept { return link_ok() && (error & 0x7F) == 0; }
};

struct ServoCounters {
  std::uint64_t ok = 0;
  std::uint64_t timeout = 0;
  std::uint64_t corrupt = 0;
  std::uint64_t port_lost = 0;
  std::uint64_t servo_error = 0;
  std::uint64_t alert = 0;
};

struct BusCounters {
  std::uint64_t transactions = 0;
  std::uint64_t tx_bytes = 0;
  std::uint64_t rx_bytes = 0;
  std::uint64_t late_bytes = 0;     // stale bytes found before a request: timeouts too tight?
  std::uint64_t stray_packets = 0;  // valid packets from servos nobody asked
  std::uint64_t port_lost = 0;
  std::uint64_t reconnects = 0;
};

// How long to wait for replies: wire time + per-reply budget + adapter latency + margin.
struct BusTiming {
  // FTDI latency timer: the adapter holds short replies this long (1 ms after the udev rule
  // or ASYNC_LOW_LATENCY; the kernel default is 16 ms).
  std::chrono::microseconds adapter_latency{1000};
  // Return Delay Time configured in the servos (Interbotix arms: 0; factory: 500 us).
  std::chrono::microseconds return_delay{0};
  // Servo firmware turnaround per reply (not published for the X series; ~50 us on MX).
  std::chrono::microseconds turnaround{100};
  // Scheduling slack for the host and USB stack.
  std::chrono::microseconds margin{2000};
};

// For exchanges outside the loop's ticks (set-up, bring-up, maintenance), which are not real
// time: each try after the first waits ten times longer for its reply (a busy host's or
// adapter's late reply is not a lost one; a silent servo still fails in well under a second).
// The margin comes back when the tries end.
class SlowerEachTry {
 public:
  explicit SlowerEachTry(BusTiming& t) : timing_(t), base_(t.margin) {}
  ~SlowerEachTry() { timing_.margin = base_; }
  SlowerEachTry(const SlowerEachTry&) = delete;
  SlowerEachTry& operator=(const SlowerEachTry&) = delete;
  // Before try `i` (0: the first, at the margin as it was).
  void before_try(int i) {
    constexpr std::chrono::microseconds kMost{500'000};
    auto m = base_;
    for (int k = 0; k < i && m < kMost; ++k)
      m *= 10;
    timing_.margin = std::max(base_, std::min(m, kMost));
  }

 private:
  BusTiming& timing_;
  const std::chrono::microseconds base_;
};

// Result of one group transaction.
struct TransactionSummary {
  std::size_t ok = 0;
  std::size_t link_errors = 0;
  std::size_t servo_errors = 0;  // includes alerts
  std::chrono::nanoseconds elapsed{0};
  bool port_lost = false;
  bool all_ok() const noexcept { return link_errors == 0 && servo_errors == 0 && !port_lost; }
};

class DxlBus;

// One (fast) sync read of `length` bytes at `address` from each id; buffers sized once.
class ReadGroup {
 public:
  ReadGroup(std::vector<std::uint8_t> ids, std::uint16_t address, std::uint16_t length, bool fast);

  std::span<const ServoReply> replies() const noexcept { return replies_; }
  const ServoReply& reply(std::size_t i) const noexcept { return replies_[i]; }
  std::span<const std::uint8_t> ids() const noexcept { return ids_; }
  std::uint16_t address() const noexcept { return address_; }
  std::uint16_t length() const noexcept { return length_; }
  bool fast() const noexcept { return fast_; }
  // A register inside the block of servo i (sign-extended); 0 if that servo has no data.
  std::int32_t value(std::size_t i, std::uint16_t address, std::uint8_t size) const noexcept;
  std::size_t request_bytes() const noexcept { return tx_size_; }
  std::size_t reply_bytes() const noexcept;

 private:
  friend class DxlBus;
  std::vector<std::uint8_t> ids_;
  std::uint16_t address_;
  std::uint16_t length_;
  bool fast_;
  std::vector<std::uint8_t> storage_;  // ids * length
  std::vector<ServoReply> replies_;
  std::vector<protocol::FastSegmentSpec> specs_;
  std::vector<protocol::FastSegment> segments_;
  std::vector<std::uint8_t> raw_;  // fast reply bytes
  std::array<std::uint8_t, protocol::kMaxPacketSize> tx_{};
  std::size_t tx_size_ = 0;
};

// One sync write of `length` bytes at `address` to each id (no reply).
class WriteGroup {
 public:
  WriteGroup(std::vector<std::uint8_t> ids, std::uint16_t address, std::uint16_t length);
  void set(std::size_t i, std::int32_t value) noexcept;
  std::span<const std::uint8_t> ids() const noexcept { return ids_; }
  std::size_t request_bytes() const noexcept {
    return protocol::sync_write_bytes(ids_.size(), length_);
  }

 private:
  friend class DxlBus;
  std::vector<std::uint8_t> ids_;
  std::uint16_t address_;
  std::uint16_t length_;
  std::vector<std::uint8_t> data_;
  std::array<std::uint8_t, protocol::kMaxPacketSize> tx_{};
};

struct PingReply {
  std::uint8_t id = 0;
  LinkStatus link = LinkStatus::kNotAttempted;
  std::uint8_t error = 0;
  std::uint16_t model = 0;
  std::uint8_t firmware = 0;
};

struct BusConfig {
  std::string path;
  std::uint32_t baud = 1000000;
  BusTiming timing{};
  PortOptions port{};  // its baud is taken from `baud`
};

class DxlBus {
 public:
  static Expected<DxlBus, PortError> open(const BusConfig& config);

  // Per-tick path; realtime-safe once the groups exist.
  TransactionSummary write(WriteGroup& group) noexcept;
  TransactionSummary read(ReadGroup& group) noexcept;
  TransactionSummary transact(WriteGroup& w, ReadGroup& r) noexcept;

  // Single-servo operations for tools and bring-up.
  PingReply ping(std::uint8_t id) noexcept;
  // Broadcast ping; the window bounds the wait (servos answer in ID order, up to ~3 ms apart).
  std::size_t broadcast_ping(std::span<PingReply> out, std::chrono::milliseconds window) noexcept;
  ServoReply read(std::uint8_t id, std::uint16_t address, std::uint16_t length) noexcept;
  ServoReply write(std::uint8_t id, std::uint16_t address,
                   std::span<const std::uint8_t> data) noexcept;
  ServoReply write_value(std::uint8_t id, std::uint16_t address, std::uint8_t size,
                         std::int32_t value) noexcept;
  // Reboot answers at once, then the servo is deaf while it boots (~0.4 s on X-series):
  // follow it with wait_until_answers().
  ServoReply reboot(std::uint8_t id) noexcept;
  // Pings until the servo answers or `bound` passes (each unanswered ping costs a read timeout,
  // so it paces itself); the time it took, or nothing.
  std::optional<std::chrono::nanoseconds> wait_until_answers(
      std::uint8_t id, std::chrono::milliseconds bound = std::chrono::milliseconds(3000)) noexcept;
  ServoReply factory_reset(std::uint8_t id, protocol::ResetOption option) noexcept;
  // Sends a packet that gets no reply (broadcast write, action, bulk write).
  LinkStatus send(std::span<const std::uint8_t> packet) noexcept;

  PortErrorKind set_baud(std::uint32_t baud) noexcept;
  std::uint32_t baud() const noexcept { return port_.baud(); }
  BusTiming& timing() noexcept { return config_.timing; }
  std::chrono::nanoseconds timeout_for(std::size_t tx_bytes, std::size_t rx_bytes,
                                       std::size_t replies) const noexcept;

  const ServoCounters& counters(std::uint8_t id) const noexcept { return servo_counters_[id]; }
  const BusCounters& bus_counters() const noexcept { return counters_; }
  const protocol::ParserStats& parser_stats() const noexcept { return parser_.stats(); }
  void reset_counters() noexcept;

  bool port_lost() const noexcept { return port_lost_; }
  // One open attempt of the same path (the symlink may point to a new device).
  bool reconnect() noexcept;
  const SerialPort& port() const noexcept { return port_; }

 private:
  DxlBus(BusConfig config, SerialPort port) : config_(std::move(config)), port_(std::move(port)) {}

  bool begin_request() noexcept;  // reconnects if needed, drains stale input
  bool send_request(std::span<const std::uint8_t> packet, TransactionSummary& s) noexcept;
  ServoReply unicast(std::span<const std::uint8_t> packet, std::uint8_t id,
                     std::size_t expected_data) noexcept;
  // Reads and parses until `on_event(event, packet)` returns true or the deadline passes;
  // false if the port vanished.
  template <class OnEvent>
  bool pump(MonoTime deadline, OnEvent&& on_event) noexcept;
  void receive_statuses(ReadGroup& g, MonoTime deadline, TransactionSummary& s) noexcept;
  void receive_fast(ReadGroup& g, MonoTime deadline, TransactionSummary& s) noexcept;
  void account(const ServoReply& r, TransactionSummary& s) noexcept;
  void lose_port() noexcept;

  BusConfig config_;
  SerialPort port_;
  protocol::PacketParser parser_{protocol::PacketParser::Mode::kStatus};
  std::array<std::uint8_t, protocol::kMaxPacketSize> tx_{};
  std::array<std::uint8_t, 512> rx_{};
  std::array<std::uint8_t, protocol::kMaxPacketSize> single_data_{};
  std::array<ServoCounters, protocol::kMaxId + 1> servo_counters_{};
  BusCounters counters_{};
  bool port_lost_ = false;
  MonoTime last_reconnect_{};
};

// A bus config in the units people type: ms of margin and adapter latency, us of return delay.
// Throws std::invalid_argument naming the flag (--margin-ms 0..10000, --latency-ms 0..1000,
// return delay 0..508 us) for anything else, NaN included.
BusConfig bus_config(const std::string& path, std::uint32_t baud, double margin_ms,
                     double latency_ms, double return_delay_us);
// "" or a warning that the port's FTDI latency timer makes every reply wait, and how to fix it.
std::string latency_timer_warning(DxlBus& bus);

// Says why a servo did not answer or what it refused, with the usual causes and what to do.
std::string describe_failure(const ServoReply& r, std::uint32_t baud);

}  // namespace avaloha::hal
