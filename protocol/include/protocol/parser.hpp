// Streaming Protocol 2.0 packet parser: byte-at-a-time or chunked, resynchronising, no allocation.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "protocol/packet.hpp"

namespace avaloha::protocol {

// What the parser found. Every failure kind is distinct so a driver can count them apart.
enum class ParseEvent : std::uint8_t {
  kNone,                   // needs more bytes
  kPacket,                 // a complete packet with a valid CRC
  kBadLength,              // header with a length that cannot be a packet; resynchronised
  kBadCrc,                 // a complete frame whose CRC does not match; resynchronised
  kBadStuffing,            // valid CRC but FF FF FD not followed by the stuffing FD
  kUnexpectedInstruction,  // a status was expected but another instruction arrived
};

const char* parse_event_name(ParseEvent e) noexcept;

// A decoded packet; the spans point into the parser and stay valid until its next call.
struct PacketView {
  std::uint8_t id = 0;
  std::uint8_t instruction = 0;
  std::span<const std::uint8_t> params;  // unstuffed; for a status, params[0] is the Error byte
  std::span<const std::uint8_t> raw;     // the whole frame as received (stuffed)

  bool is_status() const noexcept { return instruction == 0x55; }
  // Fast Sync/Bulk Read replies: one status packet from the broadcast id, never stuffed.
  bool is_fast_reply() const noexcept { return is_status() && id == kBroadcastId; }
  std::uint8_t error() const noexcept { return params.empty() ? 0 : params[0]; }
  std::span<const std::uint8_t> data() const noexcept {
    return params.empty() ? params : params.subspan(1);
  }
};

struct ParserStats {
  std::uint64_t packets = 0;
  std::uint64_t garbage_bytes = 0;  // bytes discarded while hunting for a header
  std::uint64_t bad_length = 0;
  std::uint64_t bad_crc = 0;
  std::uint64_t bad_stuffing = 0;
  std::uint64_t unexpected_instruction = 0;
};

class PacketParser {
 public:
  enum class Mode : std::uint8_t {
    kStatus,       // host side: only status packets (0x55) are valid
    kInstruction,  // servo side: any instruction packet
  };

  explicit PacketParser(Mode mode = Mode::kStatus) noexcept : mode_(mode) {}

  // Consumes bytes from the front of `in` until an event happens or `in` is empty; `in` is
  // advanced past what was consumed. Call again (even with an empty span) until it returns kNone:
  // bytes already buffered may hold further packets after a resynchronisation.
  ParseEvent next(std::span<const std::uint8_t>& in) noexcept;

  // The packet of the last kPacket event.
  const PacketView& packet() const noexcept { return packet_; }
  // Garbage bytes discarded before the last event.
  std::size_t garbage_before() const noexcept { return garbage_before_; }
  // Bytes held that do not yet form a packet (a partial frame when a timeout hits).
  std::size_t pending() const noexcept { return end_ - start_ - consume_; }
  const ParserStats& stats() const noexcept { return stats_; }

  void reset() noexcept;

 private:
  ParseEvent scan() noexcept;
  void drop(std::size_t n) noexcept { consume_ = n; }
  ParseEvent fail(ParseEvent e) noexcept;

  Mode mode_;
  std::array<std::uint8_t, kMaxPacketSize> buf_{};
  std::array<std::uint8_t, kMaxPacketSize> params_{};
  std::size_t start_ = 0;
  std::size_t end_ = 0;
  std::size_t consume_ = 0;  // consumption deferred so the last view stays valid
  std::size_t garbage_run_ = 0;
  std::size_t garbage_before_ = 0;
  PacketView packet_{};
  ParserStats stats_{};
};

}  // namespace avaloha::protocol
