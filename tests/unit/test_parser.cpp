// Streaming parser: resynchronisation, chunking and distinct failure kinds.
#include <gtest/gtest.h>

#include <array>
#include <random>
#include <vector>

#include "protocol/crc.hpp"
#include "protocol/fast_reply.hpp"
#include "protocol/packet.hpp"
#include "protocol/parser.hpp"

namespace avaloha::protocol {
namespace {

using Bytes = std::vector<std::uint8_t>;

Bytes status(std::uint8_t id, std::uint8_t err, Bytes data) {
  std::array<std::uint8_t, kMaxPacketSize> buf{};
  auto e = encode_status(buf, id, err, data);
  return {buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(e.size)};
}

struct Collected {
  std::vector<ParseEvent> events;
  std::vector<Bytes> data;
  std::vector<std::uint8_t> ids;
};

Collected feed_all(PacketParser& p, const Bytes& stream, std::size_t chunk) {
  Collected c;
  for (std::size_t off = 0; off < stream.size(); off += chunk) {
    std::span<const std::uint8_t> in(stream.data() + off, std::min(chunk, stream.size() - off));
    for (;;) {
      const auto e = p.next(in);
      if (e == ParseEvent::kNone) break;
      c.events.push_back(e);
      if (e == ParseEvent::kPacket) {
        c.ids.push_back(p.packet().id);
        c.data.emplace_back(p.packet().data().begin(), p.packet().data().end());
      }
    }
  }
  return c;
}

Bytes concat(std::initializer_list<Bytes> parts) {
  Bytes out;
  for (const auto& p : parts)
    out.insert(out.end(), p.begin(), p.end());
  return out;
}

TEST(Parser, ByteByByteAndChunksGiveTheSamePackets) {
  const Bytes stream = concat({status(1, 0, {1, 2, 3, 4}), status(2, 0, {5}), status(3, 0x80, {}),
                               status(4, 0, {0xFF, 0xFF, 0xFD, 0x01})});
  for (std::size_t chunk : {std::size_t{1}, std::size_t{3}, std::size_t{7}, stream.size()}) {
    PacketParser p;
    const auto c = feed_all(p, stream, chunk);
    ASSERT_EQ(c.ids, (std::vector<std::uint8_t>{1, 2, 3, 4})) << "chunk " << chunk;
    EXPECT_EQ(c.data[0], (Bytes{1, 2, 3, 4}));
    EXPECT_EQ(c.data[3], (Bytes{0xFF, 0xFF, 0xFD, 0x01})) << "stuffing removed";
    EXPECT_EQ(p.stats().garbage_bytes, 0u);
  }
}

TEST(Parser, SkipsGarbageIncludingFalseHeaders) {
  const Bytes stream = concat({{0x00, 0xFF, 0x13, 0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF},
                               status(7, 0, {9}),
                               {0xFF, 0xFF, 0xFD},
                               status(8, 0, {10})});
  PacketParser p;
  const auto c = feed_all(p, stream, 1);
  EXPECT_EQ(c.ids, (std::vector<std::uint8_t>{7, 8}));
  EXPECT_EQ(p.stats().garbage_bytes, 12u);
  EXPECT_EQ(p.stats().bad_crc, 0u);
}

TEST(Parser, BadCrcIsReportedAndTheNextPacketSurvives) {
  Bytes bad = status(1, 0, {1, 2, 3, 4});
  bad.back() ^= 0x5A;
  const Bytes stream = concat({bad, status(2, 0, {5, 6})});
  for (std::size_t chunk : {std::size_t{1}, stream.size()}) {
    PacketParser p;
    const auto c = feed_all(p, stream, chunk);
    ASSERT_FALSE(c.events.empty());
    EXPECT_EQ(c.events.front(), ParseEvent::kBadCrc);
    EXPECT_EQ(c.ids, (std::vector<std::uint8_t>{2}));
    EXPECT_EQ(p.stats().bad_crc, 1u);
  }
}

TEST(Parser, TruncatedPacketFollowedByAFullOneResynchronises) {
  // A reply cut short (e.g. after a timeout) swallows part of the next one; the CRC catches it.
  Bytes first = status(1, 0, {1, 2, 3, 4});
  first.erase(first.end() - 3, first.end());
  const Bytes stream = concat({first, status(2, 0, {7}), status(3, 0, {8})});
  PacketParser p;
  const auto c = feed_all(p, stream, 1);
  EXPECT_GE(p.stats().bad_crc + p.stats().bad_length, 1u);
  ASSERT_FALSE(c.ids.empty());
  EXPECT_EQ(c.ids.back(), 3);
}

TEST(Parser, BadLengthIsItsOwnKind) {
  const Bytes stream = concat({{0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x01, 0x00}, status(5, 0, {1})});
  PacketParser p;
  const auto c = feed_all(p, stream, 1);
  ASSERT_FALSE(c.events.empty());
  EXPECT_EQ(c.events.front(), ParseEvent::kBadLength);
  EXPECT_EQ(c.ids, (std::vector<std::uint8_t>{5}));
  const Bytes huge = concat({{0xFF, 0xFF, 0xFD, 0x00, 0x01, 0xFF, 0xFF, 0x55}, status(6, 0, {})});
  PacketParser q;
  const auto d = feed_all(q, huge, 4);
  EXPECT_EQ(q.stats().bad_length, 1u);
  EXPECT_EQ(d.ids, (std::vector<std::uint8_t>{6}));
}

TEST(Parser, InstructionWhereStatusExpectedIsReported) {
  std::array<std::uint8_t, 64> buf{};
  const auto e = encode_ping(buf, 1);
  Bytes stream(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(e.size));
  stream = concat({stream, status(1, 0, {})});
  PacketParser p(PacketParser::Mode::kStatus);
  const auto c = feed_all(p, stream, 1);
  ASSERT_FALSE(c.events.empty());
  EXPECT_EQ(c.events.front(), ParseEvent::kUnexpectedInstruction);
  EXPECT_EQ(c.ids, (std::vector<std::uint8_t>{1}));
  // The servo side takes instructions.
  PacketParser s(PacketParser::Mode::kInstruction);
  const auto d = feed_all(s, stream, 1);
  EXPECT_EQ(d.events.front(), ParseEvent::kPacket);
}

TEST(Parser, MissingStuffingByteIsBadStuffing) {
  // A status whose data has FF FF FD 01 unstuffed, with a valid CRC over those bytes.
  Bytes frame = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x08, 0x00, 0x55, 0x00, 0xFF, 0xFF, 0xFD, 0x01};
  const auto crc = crc16(frame);
  frame.push_back(static_cast<std::uint8_t>(crc & 0xFF));
  frame.push_back(static_cast<std::uint8_t>(crc >> 8));
  PacketParser p;
  const auto c = feed_all(p, concat({frame, status(2, 0, {})}), 1);
  ASSERT_EQ(c.events.size(), 2u);
  EXPECT_EQ(c.events[0], ParseEvent::kBadStuffing);
  EXPECT_EQ(c.ids, (std::vector<std::uint8_t>{2}));
  EXPECT_EQ(p.stats().bad_stuffing, 1u);
}

TEST(Parser, FastReplyIsNotUnstuffed) {
  const FastSegmentSpec specs[] = {{3, 4}, {7, 4}};
  std::array<std::uint8_t, 64> buf{};
  const std::size_t total = fast_reply_size(specs);
  std::size_t n = begin_fast_reply(buf, total);
  const std::uint8_t d1[] = {0xFF, 0xFF, 0xFD, 0x00};  // would need stuffing in a normal status
  const std::uint8_t d2[] = {0x1F, 0x08, 0x00, 0x00};
  n = append_fast_segment(buf, n, 0, 3, d1);
  n = append_fast_segment(buf, n, 0, 7, d2);
  ASSERT_EQ(n, total);
  PacketParser p;
  std::span<const std::uint8_t> in(buf.data(), n);
  ASSERT_EQ(p.next(in), ParseEvent::kPacket);
  EXPECT_TRUE(p.packet().is_fast_reply());
  EXPECT_EQ(p.packet().params.size(), total - 10);
}

TEST(FastReply, EManualExampleDecodes) {
  const Bytes raw = {0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x19, 0x00, 0x55, 0x00, 0x03, 0xA6,
                     0x00, 0x00, 0x00, 0x84, 0x08, 0x00, 0x07, 0x1F, 0x08, 0x00, 0x00,
                     0x16, 0xCA, 0x00, 0x04, 0xFF, 0x03, 0x00, 0x00, 0xD1, 0x9E};
  const FastSegmentSpec specs[] = {{3, 4}, {7, 4}, {4, 4}};
  std::array<FastSegment, 3> seg{};
  const auto r = decode_fast_reply(raw, specs, seg);
  EXPECT_EQ(r.error, FastReplyError::kNone);
  EXPECT_EQ(r.segments_ok, 3u);
  EXPECT_EQ(get_le(seg[0].data), 166u);
  EXPECT_EQ(get_le(seg[1].data), 2079u);
  EXPECT_EQ(get_le(seg[2].data), 1023u);
  // The builder reproduces the servo chain byte for byte.
  std::array<std::uint8_t, 64> buf{};
  std::size_t n = begin_fast_reply(buf, fast_reply_size(specs));
  for (int i = 0; i < 3; ++i)
    n = append_fast_segment(buf, n, 0, specs[i].id, seg[i].data);
  EXPECT_EQ(Bytes(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n)), raw);
}

TEST(FastReply, FastBulkReadExampleDecodes) {
  const Bytes raw = {0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x14, 0x00, 0x55, 0x00,
                     0x03, 0xA6, 0x00, 0x00, 0x00, 0x67, 0xA4, 0x00, 0x07,
                     0xA5, 0x01, 0x24, 0x74, 0x00, 0x04, 0x1F, 0xD9, 0xC1};
  const FastSegmentSpec specs[] = {{3, 4}, {7, 2}, {4, 1}};
  std::array<FastSegment, 3> seg{};
  const auto r = decode_fast_reply(raw, specs, seg);
  EXPECT_EQ(r.segments_ok, 3u);
  EXPECT_EQ(get_le(seg[1].data), 421u);
  EXPECT_EQ(get_le(seg[2].data), 31u);
}

TEST(FastReply, TruncatedReplyKeepsTheLeadingSegments) {
  const FastSegmentSpec specs[] = {{1, 4}, {2, 4}, {3, 4}};
  std::array<std::uint8_t, 64> buf{};
  std::size_t n = begin_fast_reply(buf, fast_reply_size(specs));
  const std::uint8_t d[] = {1, 0, 0, 0};
  n = append_fast_segment(buf, n, 0, 1, d);
  n = append_fast_segment(buf, n, 0, 2, d);  // servo 3 stays silent
  std::array<FastSegment, 3> seg{};
  const auto r = decode_fast_reply(std::span(buf.data(), n), specs, seg);
  EXPECT_EQ(r.segments_ok, 2u);
  EXPECT_EQ(seg[0].status, SegmentStatus::kOk);
  EXPECT_EQ(seg[1].status, SegmentStatus::kOk);
  EXPECT_EQ(seg[2].status, SegmentStatus::kMissing);
  // A corrupted byte in segment 2 fails that CRC but segment 1 stays good.
  buf[8 + 8 + 2] ^= 0x01;
  const auto r2 = decode_fast_reply(std::span(buf.data(), n), specs, seg);
  EXPECT_EQ(r2.segments_ok, 1u);
  EXPECT_EQ(seg[1].status, SegmentStatus::kBadCrc);
}

TEST(FastReply, WrongIdAndHeaderErrors) {
  const FastSegmentSpec specs[] = {{1, 4}};
  std::array<std::uint8_t, 64> buf{};
  std::size_t n = begin_fast_reply(buf, fast_reply_size(specs));
  const std::uint8_t d[] = {1, 0, 0, 0};
  n = append_fast_segment(buf, n, 0, 9, d);
  std::array<FastSegment, 1> seg{};
  EXPECT_EQ(decode_fast_reply(std::span(buf.data(), n), specs, seg).segments_ok, 0u);
  EXPECT_EQ(seg[0].status, SegmentStatus::kWrongId);
  EXPECT_EQ(decode_fast_reply(std::span(buf.data(), 5), specs, seg).error,
            FastReplyError::kIncompleteHeader);
  const FastSegmentSpec longer[] = {{1, 6}};
  EXPECT_EQ(decode_fast_reply(std::span(buf.data(), n), longer, seg).error,
            FastReplyError::kBadLength);
  buf[7] = 0x02;
  EXPECT_EQ(decode_fast_reply(std::span(buf.data(), n), specs, seg).error,
            FastReplyError::kBadHeader);
}

// Property: random packets mixed with random garbage (without header bytes) all come back.
TEST(Parser, RandomStreamsRecoverEveryPacket) {
  std::mt19937 rng(1234);
  for (int trial = 0; trial < 200; ++trial) {
    Bytes stream;
    std::vector<std::uint8_t> want_ids;
    std::vector<Bytes> want_data;
    const int packets = 1 + static_cast<int>(rng() % 8);
    for (int i = 0; i < packets; ++i) {
      const auto garbage = rng() % 6;
      for (unsigned g = 0; g < garbage; ++g)
        stream.push_back(static_cast<std::uint8_t>(rng() % 0xF0));
      Bytes data(rng() % 20);
      for (auto& b : data)
        b = static_cast<std::uint8_t>(rng() % 4 == 0 ? 0xFF : (rng() % 2 ? 0xFD : rng()));
      const auto id = static_cast<std::uint8_t>(rng() % 253);
      const Bytes pk = status(id, 0, data);
      stream.insert(stream.end(), pk.begin(), pk.end());
      want_ids.push_back(id);
      want_data.push_back(data);
    }
    PacketParser p;
    const auto c = feed_all(p, stream, 1 + rng() % 16);
    ASSERT_EQ(c.ids, want_ids) << "trial " << trial;
    ASSERT_EQ(c.data, want_data) << "trial " << trial;
  }
}

}  // namespace
}  // namespace avaloha::protocol
