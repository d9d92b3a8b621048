// libFuzzer target: the streaming status parser and the fast-reply decoder. The harness builds
// frames with correct lengths and CRCs from the input, so mutations reach the parsing logic
// instead of dying at the CRC check.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "protocol/crc.hpp"
#include "protocol/fast_reply.hpp"
#include "protocol/parser.hpp"

namespace p = avaloha::protocol;

namespace {

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

struct Reader {
  const std::uint8_t* d;
  std::size_t n;
  std::size_t i = 0;
  bool more() const { return i < n; }
  std::uint8_t byte() { return i < n ? d[i++] : 0; }
};

// Turns the input into a byte stream of valid-CRC frames (stuffed or not) mixed with raw bytes.
std::vector<std::uint8_t> make_stream(Reader& r) {
  std::vector<std::uint8_t> s;
  while (r.more() && s.size() < 4096) {
    const std::uint8_t c = r.byte();
    if ((c & 3) == 0) {
      for (int k = 0, m = c >> 2; k < m && r.more(); ++k)
        s.push_back(r.byte());
      continue;
    }
    const std::size_t start = s.size();
    const std::uint8_t id = r.byte();
    const std::uint8_t instruction = (c & 3) == 1 ? 0x55 : r.byte();
    const std::size_t n = r.byte() % 96;
    s.insert(s.end(), {0xFF, 0xFF, 0xFD, 0x00, id, 0, 0, instruction});
    for (std::size_t k = 0; k < n; ++k)
      s.push_back(r.byte());
    const std::size_t length = s.size() - start - 7 + 2;
    s[start + 5] = static_cast<std::uint8_t>(length & 0xFF);
    s[start + 6] = static_cast<std::uint8_t>(length >> 8);
    const auto crc = p::crc16({s.data() + start, s.size() - start});
    s.push_back(static_cast<std::uint8_t>(crc & 0xFF));
    s.push_back(static_cast<std::uint8_t>(crc >> 8));
    if (c & 0x80 && s.size() > start + 9) s[start + 8 + (c % (s.size() - start - 8))] ^= 1;
  }
  return s;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Reader r{data, size};
  const std::uint8_t chunk_seed = r.byte();
  const auto stream = make_stream(r);
  for (auto mode : {p::PacketParser::Mode::kStatus, p::PacketParser::Mode::kInstruction}) {
    p::PacketParser parser(mode);
    std::size_t off = 0;
    std::size_t chunk = 1 + chunk_seed % 17;
    std::uint64_t packets = 0;
    while (off < stream.size() || chunk == 0) {
      const std::size_t take = std::min(chunk, stream.size() - off);
      std::span<const std::uint8_t> in(stream.data() + off, take);
      off += take;
      for (;;) {
        const auto ev = parser.next(in);
        if (ev == p::ParseEvent::kNone) break;
        if (ev != p::ParseEvent::kPacket) continue;
        ++packets;
        const auto& pk = parser.packet();
        FUZZ_CHECK(pk.raw.size() >= 10 && pk.raw.size() <= p::kMaxPacketSize);
        FUZZ_CHECK(pk.raw[0] == 0xFF && pk.raw[1] == 0xFF && pk.raw[2] == 0xFD && pk.raw[3] == 0);
        FUZZ_CHECK(pk.params.size() + 10 <= pk.raw.size());
        const auto tail = pk.raw.size() - 2;
        FUZZ_CHECK(p::crc16(pk.raw.first(tail)) == (pk.raw[tail] | (pk.raw[tail + 1] << 8)));
        if (mode == p::PacketParser::Mode::kStatus) FUZZ_CHECK(pk.is_status());
        // Fast replies: decode against a request shape taken from the input.
        if (pk.is_fast_reply()) {
          p::FastSegmentSpec specs[4];
          p::FastSegment segs[4];
          for (auto& sp : specs)
            sp = {r.byte(), static_cast<std::uint16_t>(r.byte() % 16)};
          const auto res = p::decode_fast_reply(pk.raw, specs, segs);
          FUZZ_CHECK(res.segments_ok <= 4);
          for (const auto& sg : segs) {
            if (sg.status == p::SegmentStatus::kOk) {
              FUZZ_CHECK(sg.data.data() >= pk.raw.data() &&
                         sg.data.data() + sg.data.size() <= pk.raw.data() + pk.raw.size());
            }
          }
        }
      }
      if (take == 0) break;
      chunk = 1 + (chunk * 7 + chunk_seed) % 64;
    }
    FUZZ_CHECK(parser.stats().packets == packets);
    FUZZ_CHECK(parser.pending() <= p::kMaxPacketSize);
  }
  // The decoder on raw input too (a truncated or garbled reply straight off the wire).
  p::FastSegmentSpec specs[3] = {{1, 4}, {2, 4}, {3, 10}};
  p::FastSegment segs[3];
  p::decode_fast_reply({data, size}, specs, segs);
  return 0;
}
