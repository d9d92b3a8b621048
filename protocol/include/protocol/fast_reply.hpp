// Decoder for Fast Sync Read / Fast Bulk Read replies: one unstuffed packet, a running CRC per
// servo segment, so complete leading segments survive a servo that stays silent.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace avaloha::protocol {

struct FastSegmentSpec {
  std::uint8_t id = 0;
  std::uint16_t length = 0;  // data bytes expected from this servo
};

enum class SegmentStatus : std::uint8_t {
  kOk,
  kMissing,  // the reply ended before this segment was complete
  kBadCrc,   // the running CRC after this segment does not match
  kWrongId,  // the segment names another servo than the request
};

struct FastSegment {
  SegmentStatus status = SegmentStatus::kMissing;
  std::uint8_t error = 0;  // the servo's Error byte
  std::span<const std::uint8_t> data;
};

enum class FastReplyError : std::uint8_t {
  kNone,
  kIncompleteHeader,  // fewer than the 8 header bytes arrived
  kBadHeader,         // not FF FF FD 00 FE .. .. 55
  kBadLength,         // the length field disagrees with the request
};

struct FastReplyResult {
  FastReplyError error = FastReplyError::kNone;
  std::size_t segments_ok = 0;
  std::size_t bytes_used = 0;  // bytes of `raw` that belong to the reply
};

// Size of the complete reply for `specs`.
std::size_t fast_reply_size(std::span<const FastSegmentSpec> specs) noexcept;

// `raw` must start at the reply's header (possibly truncated). Fills one FastSegment per spec;
// the data spans point into `raw`.
FastReplyResult decode_fast_reply(std::span<const std::uint8_t> raw,
                                  std::span<const FastSegmentSpec> specs,
                                  std::span<FastSegment> out) noexcept;

// Appends one servo's segment to a reply being built in `buf` (firmware-sim chains them the way
// servos do on the bus); `used` is the reply's current size, 8 after the header. Returns the new
// size, or 0 if `buf` is too small.
std::size_t begin_fast_reply(std::span<std::uint8_t> buf, std::size_t total_length) noexcept;
std::size_t append_fast_segment(std::span<std::uint8_t> buf, std::size_t used, std::uint8_t error,
                                std::uint8_t id, std::span<const std::uint8_t> data) noexcept;

}  // namespace avaloha::protocol
