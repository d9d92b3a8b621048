// Protocol 2.0 constants and the instruction/status packet encoder (writes into caller buffers).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

namespace avaloha::protocol {

inline constexpr std::uint8_t kBroadcastId = 0xFE;
inline constexpr std::uint8_t kMaxId = 0xFC;   // 252
inline constexpr std::size_t kHeaderSize = 7;  // FF FF FD 00 ID LEN_L LEN_H
// Largest packet we build or accept; DynamixelSDK uses the same 1024-byte limit.
inline constexpr std::size_t kMaxPacketSize = 1024;

enum class Instruction : std::uint8_t {
  kPing = 0x01,
  kRead = 0x02,
  kWrite = 0x03,
  kRegWrite = 0x04,
  kAction = 0x05,
  kFactoryReset = 0x06,
  kReboot = 0x08,
  kClear = 0x10,
  kControlTableBackup = 0x20,
  kStatus = 0x55,
  kSyncRead = 0x82,
  kSyncWrite = 0x83,
  kFastSyncRead = 0x8A,
  kBulkRead = 0x92,
  kBulkWrite = 0x93,
  kFastBulkRead = 0x9A,
};

std::string_view instruction_name(std::uint8_t code) noexcept;

// Low 7 bits of a status packet's Error byte.
enum class StatusError : std::uint8_t {
  kNone = 0x00,
  kResultFail = 0x01,
  kInstructionError = 0x02,
  kCrcError = 0x03,
  kDataRangeError = 0x04,
  kDataLengthError = 0x05,
  kDataLimitError = 0x06,
  kAccessError = 0x07,
};
inline constexpr std::uint8_t kAlertBit = 0x80;  // hardware fault: read Hardware Error Status (70)

std::string_view status_error_name(std::uint8_t error_byte) noexcept;

// Hardware Error Status (address 70) bits.
namespace hw_error {
inline constexpr std::uint8_t kInputVoltage = 0x01;
inline constexpr std::uint8_t kOverheating = 0x04;
inline constexpr std::uint8_t kMotorEncoder = 0x08;
inline constexpr std::uint8_t kElectricalShock = 0x10;
inline constexpr std::uint8_t kOverload = 0x20;
}  // namespace hw_error

// Factory Reset options.
enum class ResetOption : std::uint8_t { kAll = 0xFF, kAllButId = 0x01, kAllButIdAndBaud = 0x02 };

// Why an encode failed; the encoder never writes past the buffer.
enum class EncodeError : std::uint8_t {
  kNone,
  kBufferTooSmall,
  kBadId,
  kTooLong,
  kBadArgument,
};

struct Encoded {
  std::size_t size = 0;  // bytes written; 0 on error
  EncodeError error = EncodeError::kNone;
  explicit operator bool() const noexcept { return error == EncodeError::kNone; }
};

// Generic instruction packet: header, id, length, instruction, stuffed params, CRC.
Encoded encode_instruction(std::span<std::uint8_t> out, std::uint8_t id, Instruction instruction,
                           std::span<const std::uint8_t> params) noexcept;

Encoded encode_ping(std::span<std::uint8_t> out, std::uint8_t id) noexcept;
Encoded encode_read(std::span<std::uint8_t> out, std::uint8_t id, std::uint16_t address,
                    std::uint16_t length) noexcept;
Encoded encode_write(std::span<std::uint8_t> out, std::uint8_t id, std::uint16_t address,
                     std::span<const std::uint8_t> data) noexcept;
Encoded encode_reg_write(std::span<std::uint8_t> out, std::uint8_t id, std::uint16_t address,
                         std::span<const std::uint8_t> data) noexcept;
Encoded encode_action(std::span<std::uint8_t> out, std::uint8_t id) noexcept;
Encoded encode_reboot(std::span<std::uint8_t> out, std::uint8_t id) noexcept;
Encoded encode_factory_reset(std::span<std::uint8_t> out, std::uint8_t id,
                             ResetOption option) noexcept;
// Clear (0x10) option 0x01: reset the multi-turn count.
Encoded encode_clear_multi_turn(std::span<std::uint8_t> out, std::uint8_t id) noexcept;

// Sync Read / Fast Sync Read: same `length` bytes at `address` from every id.
Encoded encode_sync_read(std::span<std::uint8_t> out, std::uint16_t address, std::uint16_t length,
                         std::span<const std::uint8_t> ids) noexcept;
Encoded encode_fast_sync_read(std::span<std::uint8_t> out, std::uint16_t address,
                              std::uint16_t length, std::span<const std::uint8_t> ids) noexcept;
// Sync Write: `data` holds ids.size() blocks of `length` bytes, in id order.
Encoded encode_sync_write(std::span<std::uint8_t> out, std::uint16_t address, std::uint16_t length,
                          std::span<const std::uint8_t> ids,
                          std::span<const std::uint8_t> data) noexcept;

struct BulkReadEntry {
  std::uint8_t id;
  std::uint16_t address;
  std::uint16_t length;
};
struct BulkWriteEntry {
  std::uint8_t id;
  std::uint16_t address;
  std::span<const std::uint8_t> data;
};
Encoded encode_bulk_read(std::span<std::uint8_t> out,
                         std::span<const BulkReadEntry> entries) noexcept;
Encoded encode_fast_bulk_read(std::span<std::uint8_t> out,
                              std::span<const BulkReadEntry> entries) noexcept;
Encoded encode_bulk_write(std::span<std::uint8_t> out,
                          std::span<const BulkWriteEntry> entries) noexcept;

// Status packet (what a servo sends); used by firmware-sim and tests.
Encoded encode_status(std::span<std::uint8_t> out, std::uint8_t id, std::uint8_t error,
                      std::span<const std::uint8_t> data) noexcept;

// Little-endian helpers for register values of 1, 2 or 4 bytes.
void put_le(std::span<std::uint8_t> out, std::uint32_t value) noexcept;
std::uint32_t get_le(std::span<const std::uint8_t> in) noexcept;
// Sign-extends a value of `size` bytes.
std::int32_t get_le_signed(std::span<const std::uint8_t> in) noexcept;

// Exact bytes on the wire of the common exchanges (before stuffing), for timeouts and limits.
constexpr std::size_t sync_write_bytes(std::size_t n, std::size_t len) {
  return 14 + n * (1 + len);
}
constexpr std::size_t sync_read_bytes(std::size_t n) {
  return 14 + n;
}
constexpr std::size_t status_bytes(std::size_t len) {
  return 11 + len;
}
constexpr std::size_t fast_reply_bytes(std::size_t n, std::size_t len) {
  return 8 + n * (len + 4);
}

}  // namespace avaloha::protocol
