#include <cstring>

#include "protocol/crc.hpp"
#include "protocol/packet.hpp"

namespace avaloha::protocol {
namespace {

// Streams a packet body into `out`, stuffing FF FF FD -> FF FF FD FD in the instruction and
// parameter region, then fills in the length and CRC.
class Writer {
 public:
  Writer(std::span<std::uint8_t> out, std::uint8_t id, std::uint8_t instruction, bool stuff)
      : out_(out), stuff_(stuff) {
    if (out_.size() < kHeaderSize + 3) {
      error_ = EncodeError::kBufferTooSmall;
      return;
    }
    out_[0] = 0xFF;
    out_[1] = 0xFF;
    out_[2] = 0xFD;
    out_[3] = 0x00;
    out_[4] = id;
    pos_ = kHeaderSize;
    byte(instruction);
  }

  void byte(std::uint8_t b) {
    if (error_ != EncodeError::kNone) return;
    emit(b);
    if (stuff_ && b == 0xFD && prev2_ == 0xFF && prev1_ == 0xFF) {
      emit(0xFD);
      prev1_ = prev2_ = 0;  // the inserted FD starts no new pattern
      return;
    }
    prev2_ = prev1_;
    prev1_ = b;
  }
  void u16(std::uint16_t v) {
    byte(static_cast<std::uint8_t>(v & 0xFFU));
    byte(static_cast<std::uint8_t>(v >> 8));
  }
  void bytes(std::span<const std::uint8_t> data) {
    for (auto b : data)
      byte(b);
  }

  Encoded finish() {
    if (error_ != EncodeError::kNone) return {0, error_};
    if (pos_ + 2 > out_.size()) return {0, EncodeError::kBufferTooSmall};
    const std::size_t length = pos_ + 2 - kHeaderSize;
    if (pos_ + 2 > kMaxPacketSize) return {0, EncodeError::kTooLong};
    out_[5] = static_cast<std::uint8_t>(length & 0xFFU);
    out_[6] = static_cast<std::uint8_t>(length >> 8);
    const std::uint16_t crc = crc16(out_.first(pos_));
    out_[pos_++] = static_cast<std::uint8_t>(crc & 0xFFU);
    out_[pos_++] = static_cast<std::uint8_t>(crc >> 8);
    return {pos_, EncodeError::kNone};
  }

  void fail(EncodeError e) {
    if (error_ == EncodeError::kNone) error_ = e;
  }

 private:
  void emit(std::uint8_t b) {
    if (pos_ + 1 > out_.size()) {
      error_ = EncodeError::kBufferTooSmall;
      return;
    }
    out_[pos_++] = b;
  }

  std::span<std::uint8_t> out_;
  bool stuff_;
  std::size_t pos_ = 0;
  std::uint8_t prev1_ = 0;
  std::uint8_t prev2_ = 0;
  EncodeError error_ = EncodeError::kNone;
};

bool valid_unicast(std::uint8_t id) {
  return id <= kMaxId;
}
bool valid_target(std::uint8_t id) {
  return id <= kMaxId || id == kBroadcastId;
}

Encoded encode_simple(std::span<std::uint8_t> out, std::uint8_t id, Instruction ins,
                      std::span<const std::uint8_t> params, bool broadcast_ok) {
  if (!(broadcast_ok ? valid_target(id) : valid_unicast(id))) return {0, EncodeError::kBadId};
  Writer w(out, id, static_cast<std::uint8_t>(ins), true);
  w.bytes(params);
  return w.finish();
}

Encoded encode_addr_data(std::span<std::uint8_t> out, std::uint8_t id, Instruction ins,
                         std::uint16_t address, std::span<const std::uint8_t> data) {
  if (!valid_target(id)) return {0, EncodeError::kBadId};
  if (data.empty()) return {0, EncodeError::kBadArgument};
  Writer w(out, id, static_cast<std::uint8_t>(ins), true);
  w.u16(address);
  w.bytes(data);
  return w.finish();
}

Encoded encode_group_read(std::span<std::uint8_t> out, Instruction ins, std::uint16_t address,
                          std::uint16_t length, std::span<const std::uint8_t> ids) {
  if (ids.empty() || length == 0) return {0, EncodeError::kBadArgument};
  Writer w(out, kBroadcastId, static_cast<std::uint8_t>(ins), true);
  w.u16(address);
  w.u16(length);
  for (auto id : ids) {
    if (!valid_unicast(id)) w.fail(EncodeError::kBadId);
    w.byte(id);
  }
  return w.finish();
}

Encoded encode_bulk_read_impl(std::span<std::uint8_t> out, Instruction ins,
                              std::span<const BulkReadEntry> entries) {
  if (entries.empty()) return {0, EncodeError::kBadArgument};
  Writer w(out, kBroadcastId, static_cast<std::uint8_t>(ins), true);
  for (const auto& e : entries) {
    if (!valid_unicast(e.id)) w.fail(EncodeError::kBadId);
    if (e.length == 0) w.fail(EncodeError::kBadArgument);
    w.byte(e.id);
    w.u16(e.address);
    w.u16(e.length);
  }
  return w.finish();
}

}  // namespace

std::string_view instruction_name(std::uint8_t code) noexcept {
  switch (static_cast<Instruction>(code)) {
    case Instruction::kPing:
      return "ping";
    case Instruction::kRead:
      return "read";
    case Instruction::kWrite:
      return "write";
    case Instruction::kRegWrite:
      return "reg_write";
    case Instruction::kAction:
      return "action";
    case Instruction::kFactoryReset:
      return "factory_reset";
    case Instruction::kReboot:
      return "reboot";
    case Instruction::kClear:
      return "clear";
    case Instruction::kControlTableBackup:
      return "control_table_backup";
    case Instruction::kStatus:
      return "status";
    case Instruction::kSyncRead:
      return "sync_read";
    case Instruction::kSyncWrite:
      return "sync_write";
    case Instruction::kFastSyncRead:
      return "fast_sync_read";
    case Instruction::kBulkRead:
      return "bulk_read";
    case Instruction::kBulkWrite:
      return "bulk_write";
    case Instruction::kFastBulkRead:
      return "fast_bulk_read";
  }
  return "unknown";
}

std::string_view status_error_name(std::uint8_t error_byte) noexcept {
  switch (static_cast<StatusError>(error_byte & 0x7FU)) {
    case StatusError::kNone:
      return "none";
    case StatusError::kResultFail:
      return "result fail";
    case StatusError::kInstructionError:
      return "instruction error";
    case StatusError::kCrcError:
      return "CRC error";
    case StatusError::kDataRangeError:
      return "data range error";
    case StatusError::kDataLengthError:
      return "data length error";
    case StatusError::kDataLimitError:
      return "data limit error";
    case StatusError::kAccessError:
      return "access error";
  }
  return "unknown error";
}

Encoded encode_instruction(std::span<std::uint8_t> out, std::uint8_t id, Instruction instruction,
                           std::span<const std::uint8_t> params) noexcept {
  return encode_simple(out, id, instruction, params, true);
}

Encoded encode_ping(std::span<std::uint8_t> out, std::uint8_t id) noexcept {
  return encode_simple(out, id, Instruction::kPing, {}, true);
}

Encoded encode_read(std::span<std::uint8_t> out, std::uint8_t id, std::uint16_t address,
                    std::uint16_t length) noexcept {
  if (length == 0) return {0, EncodeError::kBadArgument};
  const std::uint8_t p[4] = {
      static_cast<std::uint8_t>(address & 0xFFU), static_cast<std::uint8_t>(address >> 8),
      static_cast<std::uint8_t>(length & 0xFFU), static_cast<std::uint8_t>(length >> 8)};
  return encode_simple(out, id, Instruction::kRead, p, false);
}

Encoded encode_write(std::span<std::uint8_t> out, std::uint8_t id, std::uint16_t address,
                     std::span<const std::uint8_t> data) noexcept {
  return encode_addr_data(out, id, Instruction::kWrite, address, data);
}

Encoded encode_reg_write(std::span<std::uint8_t> out, std::uint8_t id, std::uint16_t address,
                         std::span<const std::uint8_t> data) noexcept {
  return encode_addr_data(out, id, Instruction::kRegWrite, address, data);
}

Encoded encode_action(std::span<std::uint8_t> out, std::uint8_t id) noexcept {
  return encode_simple(out, id, Instruction::kAction, {}, true);
}

Encoded encode_reboot(std::span<std::uint8_t> out, std::uint8_t id) noexcept {
  return encode_simple(out, id, Instruction::kReboot, {}, true);
}

Encoded encode_factory_reset(std::span<std::uint8_t> out, std::uint8_t id,
                             ResetOption option) noexcept {
  // Servos refuse a broadcast reset of everything (it would give every servo ID 1).
  if (id == kBroadcastId && option == ResetOption::kAll) return {0, EncodeError::kBadArgument};
  const std::uint8_t p[1] = {static_cast<std::uint8_t>(option)};
  return encode_simple(out, id, Instruction::kFactoryReset, p, true);
}

Encoded encode_clear_multi_turn(std::span<std::uint8_t> out, std::uint8_t id) noexcept {
  const std::uint8_t p[5] = {0x01, 0x44, 0x58, 0x4C, 0x22};
  return encode_simple(out, id, Instruction::kClear, p, true);
}

Encoded encode_sync_read(std::span<std::uint8_t> out, std::uint16_t address, std::uint16_t length,
                         std::span<const std::uint8_t> ids) noexcept {
  return encode_group_read(out, Instruction::kSyncRead, address, length, ids);
}

Encoded encode_fast_sync_read(std::span<std::uint8_t> out, std::uint16_t address,
                              std::uint16_t length, std::span<const std::uint8_t> ids) noexcept {
  return encode_group_read(out, Instruction::kFastSyncRead, address, length, ids);
}

Encoded encode_sync_write(std::span<std::uint8_t> out, std::uint16_t address, std::uint16_t length,
                          std::span<const std::uint8_t> ids,
                          std::span<const std::uint8_t> data) noexcept {
  if (ids.empty() || length == 0 || data.size() != ids.size() * length) {
    return {0, EncodeError::kBadArgument};
  }
  Writer w(out, kBroadcastId, static_cast<std::uint8_t>(Instruction::kSyncWrite), true);
  w.u16(address);
  w.u16(length);
  for (std::size_t i = 0; i < ids.size(); ++i) {
    if (!valid_unicast(ids[i])) w.fail(EncodeError::kBadId);
    w.byte(ids[i]);
    w.bytes(data.subspan(i * length, length));
  }
  return w.finish();
}

Encoded encode_bulk_read(std::span<std::uint8_t> out,
                         std::span<const BulkReadEntry> entries) noexcept {
  return encode_bulk_read_impl(out, Instruction::kBulkRead, entries);
}

Encoded encode_fast_bulk_read(std::span<std::uint8_t> out,
                              std::span<const BulkReadEntry> entries) noexcept {
  return encode_bulk_read_impl(out, Instruction::kFastBulkRead, entries);
}

Encoded encode_bulk_write(std::span<std::uint8_t> out,
                          std::span<const BulkWriteEntry> entries) noexcept {
  if (entries.empty()) return {0, EncodeError::kBadArgument};
  Writer w(out, kBroadcastId, static_cast<std::uint8_t>(Instruction::kBulkWrite), true);
  for (const auto& e : entries) {
    if (!valid_unicast(e.id)) w.fail(EncodeError::kBadId);
    if (e.data.empty()) w.fail(EncodeError::kBadArgument);
    w.byte(e.id);
    w.u16(e.address);
    w.u16(static_cast<std::uint16_t>(e.data.size()));
    w.bytes(e.data);
  }
  return w.finish();
}

Encoded encode_status(std::span<std::uint8_t> out, std::uint8_t id, std::uint8_t error,
                      std::span<const std::uint8_t> data) noexcept {
  if (!valid_unicast(id)) return {0, EncodeError::kBadId};
  Writer w(out, id, static_cast<std::uint8_t>(Instruction::kStatus), true);
  w.byte(error);
  w.bytes(data);
  return w.finish();
}

void put_le(std::span<std::uint8_t> out, std::uint32_t value) noexcept {
  for (std::size_t i = 0; i < out.size() && i < 4; ++i) {
    out[i] = static_cast<std::uint8_t>((value >> (8 * i)) & 0xFFU);
  }
}

std::uint32_t get_le(std::span<const std::uint8_t> in) noexcept {
  std::uint32_t v = 0;
  for (std::size_t i = 0; i < in.size() && i < 4; ++i)
    v |= std::uint32_t{in[i]} << (8 * i);
  return v;
}

std::int32_t get_le_signed(std::span<const std::uint8_t> in) noexcept {
  const std::uint32_t v = get_le(in);
  switch (in.size()) {
    case 1:
      return static_cast<std::int8_t>(v);
    case 2:
      return static_cast<std::int16_t>(v);
    default:
      return static_cast<std::int32_t>(v);
  }
}

}  // namespace avaloha::protocol
