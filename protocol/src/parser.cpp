#include "protocol/parser.hpp"

#include <algorithm>
#include <cstring>

#include "protocol/crc.hpp"

namespace avaloha::protocol {
namespace {
constexpr std::uint8_t kHeader[4] = {0xFF, 0xFF, 0xFD, 0x00};
}

const char* parse_event_name(ParseEvent e) noexcept {
  switch (e) {
    case ParseEvent::kNone:
      return "none";
    case ParseEvent::kPacket:
      return "packet";
    case ParseEvent::kBadLength:
      return "bad length";
    case ParseEvent::kBadCrc:
      return "bad CRC";
    case ParseEvent::kBadStuffing:
      return "bad byte stuffing";
    case ParseEvent::kUnexpectedInstruction:
      return "unexpected instruction";
  }
  return "?";
}

void PacketParser::reset() noexcept {
  start_ = end_ = consume_ = 0;
  garbage_run_ = garbage_before_ = 0;
  packet_ = {};
}

ParseEvent PacketParser::fail(ParseEvent e) noexcept {
  // Drop one byte and rescan: the real packet may start inside the rejected frame.
  drop(1);
  garbage_before_ = garbage_run_;
  garbage_run_ = 0;
  switch (e) {
    case ParseEvent::kBadLength:
      ++stats_.bad_length;
      break;
    case ParseEvent::kBadCrc:
      ++stats_.bad_crc;
      break;
    case ParseEvent::kUnexpectedInstruction:
      ++stats_.unexpected_instruction;
      break;
    default:
      break;
  }
  return e;
}

ParseEvent PacketParser::next(std::span<const std::uint8_t>& in) noexcept {
  for (;;) {
    const ParseEvent e = scan();
    if (e != ParseEvent::kNone) return e;
    if (in.empty()) return ParseEvent::kNone;
    if (end_ == buf_.size()) {
      // scan() only waits while a frame fits, so compacting always frees room.
      std::memmove(buf_.data(), buf_.data() + start_, end_ - start_);
      end_ -= start_;
      start_ = 0;
    }
    const std::size_t take = std::min(in.size(), buf_.size() - end_);
    std::memcpy(buf_.data() + end_, in.data(), take);
    end_ += take;
    in = in.subspan(take);
  }
}

ParseEvent PacketParser::scan() noexcept {
  start_ += consume_;
  consume_ = 0;
  for (;;) {
    const std::size_t n = end_ - start_;
    const std::uint8_t* p = buf_.data() + start_;
    if (n == 0) {
      start_ = end_ = 0;
      return ParseEvent::kNone;
    }
    const std::size_t k = std::min<std::size_t>(n, 4);
    if (std::memcmp(p, kHeader, k) != 0 || (n >= 5 && (p[4] == 0xFD || p[4] == 0xFF))) {
      ++start_;
      ++garbage_run_;
      ++stats_.garbage_bytes;
      continue;
    }
    if (n < kHeaderSize) return ParseEvent::kNone;
    const std::size_t length = std::size_t{p[5]} | (std::size_t{p[6]} << 8);
    if (length < 3 || length + kHeaderSize > kMaxPacketSize) return fail(ParseEvent::kBadLength);
    if (n < kHeaderSize + 1) return ParseEvent::kNone;
    const std::uint8_t instruction = p[7];
    if (mode_ == Mode::kStatus && instruction != static_cast<std::uint8_t>(Instruction::kStatus)) {
      return fail(ParseEvent::kUnexpectedInstruction);
    }
    // A status carries at least its Error byte.
    if (instruction == 0x55 && length < 4) return fail(ParseEvent::kBadLength);
    const std::size_t total = kHeaderSize + length;
    if (n < total) return ParseEvent::kNone;
    const std::uint16_t want = static_cast<std::uint16_t>(p[total - 2] | (p[total - 1] << 8));
    if (crc16({p, total - 2}) != want) return fail(ParseEvent::kBadCrc);

    garbage_before_ = garbage_run_;
    garbage_run_ = 0;
    const std::uint8_t id = p[4];
    const bool stuffed = !(instruction == 0x55 && id == kBroadcastId);
    // Parameters sit between the instruction byte and the CRC.
    const std::uint8_t* src = p + kHeaderSize + 1;
    const std::size_t src_len = length - 3;
    std::size_t out = 0;
    bool bad_stuffing = false;
    for (std::size_t i = 0; i < src_len; ++i) {
      params_[out++] = src[i];
      // The stuffing scan starts at the instruction byte, which is never FF.
      if (stuffed && src[i] == 0xFD && out >= 3 && params_[out - 2] == 0xFF &&
          params_[out - 3] == 0xFF) {
        if (i + 1 < src_len && src[i + 1] == 0xFD) {
          ++i;  // skip the inserted byte
        } else {
          bad_stuffing = true;
          break;
        }
      }
    }
    drop(total);
    if (bad_stuffing) {
      ++stats_.bad_stuffing;
      return ParseEvent::kBadStuffing;
    }
    packet_.id = id;
    packet_.instruction = instruction;
    packet_.params = {params_.data(), out};
    packet_.raw = {p, total};
    ++stats_.packets;
    return ParseEvent::kPacket;
  }
}

}  // namespace avaloha::protocol
