// E-manual test vectors: every instruction encodes byte for byte, every status decodes.
#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <sstream>
#include <string>
#include <vector>

#include "protocol/crc.hpp"
#include "protocol/packet.hpp"
#include "protocol/parser.hpp"

namespace avaloha::protocol {
namespace {

std::vector<std::uint8_t> hex(const std::string& s) {
  std::vector<std::uint8_t> out;
  std::istringstream in(s);
  std::string byte;
  while (in >> byte)
    out.push_back(static_cast<std::uint8_t>(std::stoul(byte, nullptr, 16)));
  return out;
}

std::vector<std::uint8_t> bytes(std::span<const std::uint8_t> buf, Encoded e) {
  EXPECT_TRUE(e) << "encode failed";
  return {buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(e.size)};
}

class Codec : public ::testing::Test {
 protected:
  std::array<std::uint8_t, kMaxPacketSize> buf{};
};

TEST(Crc, CatalogueCheckValue) {
  const std::string s = "123456789";
  std::vector<std::uint8_t> v(s.begin(), s.end());
  EXPECT_EQ(crc16(v), 0xFEE8);
}

TEST(Crc, RunningCrcEqualsWholeCrc) {
  auto v = hex("FF FF FD 00 01 07 00 02 84 00 04 00");
  const auto whole = crc16(v);
  const auto part = crc16(std::span(v).subspan(5), crc16(std::span(v).first(5)));
  EXPECT_EQ(whole, part);
  EXPECT_EQ(whole, 0x151D);
}

TEST_F(Codec, Ping) {
  EXPECT_EQ(bytes(buf, encode_ping(buf, 1)), hex("FF FF FD 00 01 03 00 01 19 4E"));
  EXPECT_EQ(bytes(buf, encode_ping(buf, kBroadcastId)), hex("FF FF FD 00 FE 03 00 01 31 42"));
}

TEST_F(Codec, ReadWriteRegWrite) {
  EXPECT_EQ(bytes(buf, encode_read(buf, 1, 132, 4)),
            hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"));
  const std::uint8_t pos512[4] = {0x00, 0x02, 0x00, 0x00};
  EXPECT_EQ(bytes(buf, encode_write(buf, 1, 116, pos512)),
            hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"));
  const std::uint8_t vel200[4] = {0xC8, 0, 0, 0};
  EXPECT_EQ(bytes(buf, encode_reg_write(buf, 1, 104, vel200)),
            hex("FF FF FD 00 01 09 00 04 68 00 C8 00 00 00 AE 8E"));
  const std::uint8_t one[1] = {1};
  EXPECT_EQ(bytes(buf, encode_write(buf, 1, 64, one)),
            hex("FF FF FD 00 01 06 00 03 40 00 01 DB 66"));
}

TEST_F(Codec, ActionResetRebootClear) {
  EXPECT_EQ(bytes(buf, encode_action(buf, 1)), hex("FF FF FD 00 01 03 00 05 02 CE"));
  EXPECT_EQ(bytes(buf, encode_factory_reset(buf, 1, ResetOption::kAllButId)),
            hex("FF FF FD 00 01 04 00 06 01 A1 E6"));
  EXPECT_EQ(bytes(buf, encode_reboot(buf, 1)), hex("FF FF FD 00 01 03 00 08 2F 4E"));
  EXPECT_EQ(bytes(buf, encode_clear_multi_turn(buf, 1)),
            hex("FF FF FD 00 01 08 00 10 01 44 58 4C 22 B1 DC"));
  const std::uint8_t backup[5] = {0x01, 0x43, 0x54, 0x52, 0x4C};
  EXPECT_EQ(bytes(buf, encode_instruction(buf, 1, Instruction::kControlTableBackup, backup)),
            hex("FF FF FD 00 01 08 00 20 01 43 54 52 4C 16 F5"));
}

TEST_F(Codec, ControlTableRestoreErratum) {
  // The e-manual prints CRC 92 F5 for the restore example; the right CRC is 9E F5.
  const std::uint8_t restore[5] = {0x02, 0x43, 0x54, 0x52, 0x4C};
  EXPECT_EQ(bytes(buf, encode_instruction(buf, 1, Instruction::kControlTableBackup, restore)),
            hex("FF FF FD 00 01 08 00 20 02 43 54 52 4C 9E F5"));
}

TEST_F(Codec, BroadcastFactoryResetAllIsRefused) {
  const auto e = encode_factory_reset(buf, kBroadcastId, ResetOption::kAll);
  EXPECT_FALSE(e);
  EXPECT_EQ(e.error, EncodeError::kBadArgument);
}

TEST_F(Codec, SyncReadAndFastSyncRead) {
  const std::uint8_t ids12[] = {1, 2};
  EXPECT_EQ(bytes(buf, encode_sync_read(buf, 132, 4, ids12)),
            hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"));
  const std::uint8_t ids374[] = {3, 7, 4};
  EXPECT_EQ(bytes(buf, encode_fast_sync_read(buf, 132, 4, ids374)),
            hex("FF FF FD 00 FE 0A 00 8A 84 00 04 00 03 07 04 20 F2"));
}

TEST_F(Codec, SyncWrite) {
  const std::uint8_t ids[] = {1, 2};
  const std::uint8_t data[] = {0x96, 0, 0, 0, 0xAA, 0, 0, 0};
  EXPECT_EQ(bytes(buf, encode_sync_write(buf, 116, 4, ids, data)),
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"));
  const std::uint8_t ids3[] = {1, 2, 3};
  std::uint8_t d3[12];
  put_le(std::span(d3).subspan(0, 4), 2048);
  put_le(std::span(d3).subspan(4, 4), 1024);
  put_le(std::span(d3).subspan(8, 4), 3072);
  EXPECT_EQ(bytes(buf, encode_sync_write(buf, 116, 4, ids3, d3)),
            hex("FF FF FD 00 FE 16 00 83 74 00 04 00 01 00 08 00 00 02 00 04 00 00 03 00 0C 00 "
                "00 03 0B"));
  EXPECT_EQ(sync_write_bytes(3, 4), 29u);
}

TEST_F(Codec, SyncWriteRejectsMismatchedData) {
  const std::uint8_t ids[] = {1, 2};
  const std::uint8_t data[] = {0, 0, 0, 0};
  EXPECT_EQ(encode_sync_write(buf, 116, 4, ids, data).error, EncodeError::kBadArgument);
  const std::uint8_t bad_ids[] = {1, 0xFD};
  const std::uint8_t d8[8] = {};
  EXPECT_EQ(encode_sync_write(buf, 116, 4, bad_ids, d8).error, EncodeError::kBadId);
}

TEST_F(Codec, BulkReadWriteFastBulkRead) {
  const BulkReadEntry br[] = {{1, 144, 2}, {2, 146, 1}};
  EXPECT_EQ(bytes(buf, encode_bulk_read(buf, br)),
            hex("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05"));
  const std::uint8_t v160[] = {0xA0, 0x00};
  const std::uint8_t v80[] = {0x50};
  const BulkWriteEntry bw[] = {{1, 32, v160}, {2, 31, v80}};
  EXPECT_EQ(bytes(buf, encode_bulk_write(buf, bw)),
            hex("FF FF FD 00 FE 10 00 93 01 20 00 02 00 A0 00 02 1F 00 01 00 50 B7 68"));
  // The e-manual prints 20 F2 (copied from Fast Sync Read); the right CRC is DA 2D.
  const BulkReadEntry fbr[] = {{3, 132, 4}, {7, 124, 2}, {4, 146, 1}};
  EXPECT_EQ(bytes(buf, encode_fast_bulk_read(buf, fbr)),
            hex("FF FF FD 00 FE 12 00 9A 03 84 00 04 00 07 7C 00 02 00 04 92 00 01 00 DA 2D"));
}

TEST_F(Codec, StuffingGrowsLengthAndRoundTrips) {
  const std::uint8_t data[] = {0xFF, 0xFF, 0xFD, 0x00};
  const auto enc = bytes(buf, encode_write(buf, 1, 116, data));
  EXPECT_EQ(enc, hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7"));
  PacketParser p(PacketParser::Mode::kInstruction);
  std::span<const std::uint8_t> in(enc);
  ASSERT_EQ(p.next(in), ParseEvent::kPacket);
  const auto params = p.packet().params;
  EXPECT_EQ(std::vector<std::uint8_t>(params.begin(), params.end()), hex("74 00 FF FF FD 00"));
}

TEST_F(Codec, StatusPackets) {
  const std::uint8_t ping_data[] = {0x06, 0x04, 0x26};
  EXPECT_EQ(bytes(buf, encode_status(buf, 1, 0, ping_data)),
            hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"));
  EXPECT_EQ(bytes(buf, encode_status(buf, 2, 0, ping_data)),
            hex("FF FF FD 00 02 07 00 55 00 06 04 26 6F 6D"));
  EXPECT_EQ(bytes(buf, encode_status(buf, 1, 0, {})), hex("FF FF FD 00 01 04 00 55 00 A1 0C"));
  EXPECT_EQ(bytes(buf, encode_status(buf, 1, kAlertBit, {})),
            hex("FF FF FD 00 01 04 00 55 80 A2 8F"));
  const std::uint8_t v166[] = {0xA6, 0, 0, 0};
  EXPECT_EQ(bytes(buf, encode_status(buf, 1, 0, v166)),
            hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"));
}

struct StatusVector {
  const char* bytes;
  std::uint8_t id;
  std::uint8_t error;
  std::int32_t value;
};

class StatusDecode : public ::testing::TestWithParam<StatusVector> {};

TEST_P(StatusDecode, DecodesByteForByte) {
  const auto v = hex(GetParam().bytes);
  PacketParser p;
  std::span<const std::uint8_t> in(v);
  ASSERT_EQ(p.next(in), ParseEvent::kPacket);
  EXPECT_EQ(p.packet().id, GetParam().id);
  EXPECT_EQ(p.packet().error(), GetParam().error);
  EXPECT_EQ(get_le_signed(p.packet().data()), GetParam().value);
  EXPECT_EQ(p.packet().raw.size(), v.size());
  EXPECT_EQ(p.next(in), ParseEvent::kNone);
}

INSTANTIATE_TEST_SUITE_P(
    EManual, StatusDecode,
    ::testing::Values(StatusVector{"FF FF FD 00 01 07 00 55 00 06 04 26 65 5D", 1, 0, 0x260406},
                      StatusVector{"FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0", 1, 0, 166},
                      StatusVector{"FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE", 2, 0, 2079},
                      StatusVector{"FF FF FD 00 01 06 00 55 00 77 00 C3 69", 1, 0, 119},
                      StatusVector{"FF FF FD 00 02 05 00 55 00 24 8B A9", 2, 0, 36},
                      StatusVector{"FF FF FD 00 01 04 00 55 80 A2 8F", 1, 0x80, 0}));

TEST(LittleEndian, SignExtension) {
  std::uint8_t b[4];
  put_le(b, static_cast<std::uint32_t>(-5));
  EXPECT_EQ(get_le_signed(b), -5);
  EXPECT_EQ(get_le_signed(std::span<const std::uint8_t>(b, 2)), -5);
  EXPECT_EQ(get_le(std::span<const std::uint8_t>(b, 2)), 0xFFFBu);
}

}  // namespace
}  // namespace avaloha::protocol
