#include "protocol/crc.hpp"

#include <array>

namespace avaloha::protocol {
namespace {

constexpr std::array<std::uint16_t, 256> make_table() {
  std::array<std::uint16_t, 256> table{};
  for (unsigned i = 0; i < 256; ++i) {
    auto c = static_cast<std::uint16_t>(i << 8);
    for (int bit = 0; bit < 8; ++bit) {
      c = static_cast<std::uint16_t>((c & 0x8000U) ? ((c << 1) ^ 0x8005U) : (c << 1));
    }
    table[i] = c;
  }
  return table;
}

constexpr auto kTable = make_table();
static_assert(kTable[1] == 0x8005);

}  // namespace

std::uint16_t crc16(std::span<const std::uint8_t> bytes, std::uint16_t crc) noexcept {
  for (std::uint8_t b : bytes) {
    crc = static_cast<std::uint16_t>((crc << 8) ^ kTable[((crc >> 8) ^ b) & 0xFFU]);
  }
  return crc;
}

}  // namespace avaloha::protocol
