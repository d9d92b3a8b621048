// CRC-16 of Dynamixel Protocol 2.0 (poly 0x8005, init 0, not reflected: CRC-16/BUYPASS).
#pragma once

#include <cstdint>
#include <span>

namespace avaloha::protocol {

// Continues a CRC over `bytes`; pass the previous result as `crc` to extend a running CRC
// (fast sync read replies carry one per servo segment).
std::uint16_t crc16(std::span<const std::uint8_t> bytes, std::uint16_t crc = 0) noexcept;

}  // namespace avaloha::protocol
