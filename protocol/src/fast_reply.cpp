#include "protocol/fast_reply.hpp"

#include <cstring>

#include "protocol/crc.hpp"
#include "protocol/packet.hpp"

namespace avaloha::protocol {

std::size_t fast_reply_size(std::span<const FastSegmentSpec> specs) noexcept {
  std::size_t n = 8;
  for (const auto& s : specs)
    n += std::size_t{s.length} + 4;
  return n;
}

FastReplyResult decode_fast_reply(std::span<const std::uint8_t> raw,
                                  std::span<const FastSegmentSpec> specs,
                                  std::span<FastSegment> out) noexcept {
  FastReplyResult r;
  for (std::size_t i = 0; i < out.size(); ++i)
    out[i] = FastSegment{};
  if (raw.size() < 8) {
    r.error = FastReplyError::kIncompleteHeader;
    return r;
  }
  if (raw[0] != 0xFF || raw[1] != 0xFF || raw[2] != 0xFD || raw[3] != 0x00 ||
      raw[4] != kBroadcastId || raw[7] != 0x55) {
    r.error = FastReplyError::kBadHeader;
    return r;
  }
  const std::size_t total = fast_reply_size(specs);
  const std::size_t length = std::size_t{raw[5]} | (std::size_t{raw[6]} << 8);
  if (length + kHeaderSize != total) {
    r.error = FastReplyError::kBadLength;
    return r;
  }
  std::uint16_t crc = crc16(raw.first(8));
  std::size_t off = 8;
  for (std::size_t i = 0; i < specs.size() && i < out.size(); ++i) {
    const std::size_t seg = std::size_t{specs[i].length} + 4;
    if (off + seg > raw.size()) break;  // this and later segments stay kMissing
    // Error and ID, then data: the CRC runs over everything from the header on.
    crc = crc16(raw.subspan(off, seg - 2), crc);
    const std::uint16_t want =
        static_cast<std::uint16_t>(raw[off + seg - 2] | (raw[off + seg - 1] << 8));
    FastSegment& s = out[i];
    s.error = raw[off];
    s.data = raw.subspan(off + 2, specs[i].length);
    if (crc != want) {
      s.status = SegmentStatus::kBadCrc;
    } else if (raw[off + 1] != specs[i].id) {
      s.status = SegmentStatus::kWrongId;
    } else {
      s.status = SegmentStatus::kOk;
      ++r.segments_ok;
    }
    crc = crc16(raw.subspan(off + seg - 2, 2), crc);
    off += seg;
  }
  r.bytes_used = off < raw.size() ? off : raw.size();
  return r;
}

std::size_t begin_fast_reply(std::span<std::uint8_t> buf, std::size_t total_length) noexcept {
  if (buf.size() < 8 || total_length < 8) return 0;
  const std::size_t length = total_length - kHeaderSize;
  const std::uint8_t h[8] = {0xFF,
                             0xFF,
                             0xFD,
                             0x00,
                             kBroadcastId,
                             static_cast<std::uint8_t>(length & 0xFFU),
                             static_cast<std::uint8_t>(length >> 8),
                             0x55};
  std::memcpy(buf.data(), h, 8);
  return 8;
}

std::size_t append_fast_segment(std::span<std::uint8_t> buf, std::size_t used, std::uint8_t error,
                                std::uint8_t id, std::span<const std::uint8_t> data) noexcept {
  const std::size_t need = used + data.size() + 4;
  if (need > buf.size() || used < 8) return 0;
  buf[used] = error;
  buf[used + 1] = id;
  if (!data.empty()) std::memcpy(buf.data() + used + 2, data.data(), data.size());
  const std::uint16_t crc = crc16(buf.first(used + 2 + data.size()));
  buf[need - 2] = static_cast<std::uint8_t>(crc & 0xFFU);
  buf[need - 1] = static_cast<std::uint8_t>(crc >> 8);
  return need;
}

}  // namespace avaloha::protocol
