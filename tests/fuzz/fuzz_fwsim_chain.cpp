// libFuzzer target: firmware-sim's instruction handling (what a buggy host could send it), on
// every layout (the av7 arm and the three-arm bus included) and with faults turned on. Frames
// are built with valid CRCs from the input so mutations reach the dispatch logic.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "fwsim/chain.hpp"
#include "fwsim/commands.hpp"
#include "protocol/crc.hpp"
#include "protocol/parser.hpp"

namespace p = avaloha::protocol;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::uint8_t kInstructions[] = {0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10,
                                               0x20, 0x55, 0x82, 0x83, 0x8A, 0x92, 0x93, 0x9A};
  static const char* kLayouts[] = {"vx300s", "wx250s", "av7", "three_arms"};
  std::size_t i = 0;
  auto byte = [&] { return i < size ? data[i++] : std::uint8_t{0}; };
  avaloha::fwsim::Chain chain(*p::find_layout(kLayouts[byte() % 4]), {}, 1);
  // Faults as firmware-sim's commands set them: each bit of one byte turns one on.
  static const char* kFaults[] = {
      "corrupt arm rate=0.3", "garbage arm all 7",      "drop arm 2",     "delay arm 5 all",
      "silence arm 3",        "hwerror arm 2 overload", "load arm 4 400", "unsilence arm 3"};
  const std::uint8_t faults = byte();
  for (int k = 0; k < 8; ++k)
    if (faults & (1u << k))
      avaloha::fwsim::apply_command(avaloha::fwsim::parse_command(kFaults[k]), chain);
  std::vector<avaloha::fwsim::Reply> replies;
  while (i < size) {
    std::vector<std::uint8_t> f = {0xFF, 0xFF, 0xFD, 0x00};
    const std::uint8_t sel = byte();
    f.push_back(sel & 0x80 ? 0xFE : static_cast<std::uint8_t>(sel % 12));
    f.push_back(0);
    f.push_back(0);
    f.push_back(kInstructions[byte() % sizeof kInstructions]);
    const std::size_t n = byte() % 64;
    for (std::size_t k = 0; k < n; ++k)
      f.push_back(byte());
    const std::size_t length = f.size() - 7 + 2;
    f[5] = static_cast<std::uint8_t>(length & 0xFF);
    f[6] = static_cast<std::uint8_t>(length >> 8);
    const auto crc = p::crc16(f);
    f.push_back(static_cast<std::uint8_t>(crc & 0xFF));
    f.push_back(static_cast<std::uint8_t>(crc >> 8));
    p::PacketParser parser(p::PacketParser::Mode::kInstruction);
    std::span<const std::uint8_t> in(f);
    for (auto ev = parser.next(in); ev != p::ParseEvent::kNone; ev = parser.next(in)) {
      if (ev != p::ParseEvent::kPacket) continue;
      replies.clear();
      chain.handle(parser.packet(), sel & 0x40 ? 57600 : 1000000, replies);
      for (const auto& r : replies) {
        if (r.bytes.size() > p::kMaxPacketSize + 255) std::abort();  // + garbage before it
      }
    }
    chain.advance(0.005 * (sel & 7));
  }
  return 0;
}
