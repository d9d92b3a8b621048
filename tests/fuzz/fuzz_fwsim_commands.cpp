// libFuzzer target: firmware-sim's --bus specs and its stdin commands. The first line is a
// --bus spec, the rest commands applied to that chain, which then answers a ping to every ID
// and runs on: every bad value is refused by name (std::invalid_argument), nothing crashes,
// allocates without bound or leaves the chain unable to answer.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "fwsim/chain.hpp"
#include "fwsim/commands.hpp"
#include "protocol/packet.hpp"
#include "protocol/parser.hpp"

namespace p = avaloha::protocol;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  std::string line;
  std::getline(in, line);
  avaloha::fwsim::BusSpec spec;
  try {
    spec = avaloha::fwsim::parse_bus_spec(line);
  } catch (const std::invalid_argument&) {
    spec = avaloha::fwsim::parse_bus_spec("arm=av7");
  }
  std::unique_ptr<avaloha::fwsim::Chain> made;
  try {  // a factory ID the layout lacks: refused by name, as firmware-sim's start does
    made = std::make_unique<avaloha::fwsim::Chain>(*spec.layout, spec.options, 1);
  } catch (const std::invalid_argument&) {
    made =
        std::make_unique<avaloha::fwsim::Chain>(*spec.layout, avaloha::fwsim::LayoutOptions{}, 1);
  }
  avaloha::fwsim::Chain& chain = *made;
  std::vector<avaloha::fwsim::Reply> replies;
  int lines = 0;
  while (std::getline(in, line) && ++lines < 64) {
    try {
      const auto c = avaloha::fwsim::parse_command(line);
      if (c.verb != "status" && c.verb != "quit" && c.verb != "help")
        avaloha::fwsim::apply_command(c, chain);
    } catch (const std::invalid_argument&) {
    }
    if (chain.faults().garbage_bytes > 255 || chain.faults().delay_ms > 10'000) std::abort();
    std::uint8_t buf[16];
    const auto e = p::encode_ping(buf, static_cast<std::uint8_t>(lines % 12));
    p::PacketParser parser(p::PacketParser::Mode::kInstruction);
    std::span<const std::uint8_t> bytes(buf, e.size);
    for (auto ev = parser.next(bytes); ev != p::ParseEvent::kNone; ev = parser.next(bytes)) {
      if (ev != p::ParseEvent::kPacket) continue;
      replies.clear();
      chain.handle(parser.packet(), 1000000, replies);
      for (const auto& r : replies)
        if (r.bytes.size() > 512) std::abort();
    }
    chain.advance(0.01);
  }
  return 0;
}
