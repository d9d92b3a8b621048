// A simulated servo chain on one bus: instruction dispatch as the servos do it, plus faults.
#pragma once

#include <cstdint>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "fwsim/servo.hpp"
#include "protocol/arm_layout.hpp"
#include "protocol/parser.hpp"

namespace avaloha::fwsim {

// Bytes to put on the bus after waiting `delay_us` (the servo's Return Delay Time).
struct Reply {
  std::uint32_t delay_us = 0;
  std::vector<std::uint8_t> bytes;
};

// How often a fault fires: the next `remaining` times (-1 = always), or with probability `rate`;
// after letting `skip` replies through untouched (a loss placed at one exchange of a sequence).
struct FaultTrigger {
  int remaining = 0;
  double rate = 0.0;
  int skip = 0;
  bool active() const noexcept { return remaining != 0 || rate > 0.0; }
  bool fire(std::mt19937_64& rng);
};

struct Faults {
  FaultTrigger drop;     // swallow a reply
  FaultTrigger corrupt;  // flip a CRC byte
  FaultTrigger garbage;  // put random bytes before a reply
  FaultTrigger delay;    // hold a reply back by delay_ms
  std::uint32_t delay_ms = 100;
  std::uint32_t garbage_bytes = 5;
  std::set<std::uint8_t> silent;  // servos that neither execute nor answer (unpowered, unplugged)
};

struct ChainStats {
  std::uint64_t instructions = 0;
  std::uint64_t replies = 0;
  std::uint64_t dropped = 0;
  std::uint64_t corrupted = 0;
  std::uint64_t garbage = 0;
  std::uint64_t delayed = 0;
  std::uint64_t wrong_baud = 0;  // packets no servo could hear at the port's speed
  std::uint64_t oversized = 0;   // fast reads whose reply would exceed a packet
  std::uint64_t collisions = 0;  // replies of two servos sharing an ID, garbled on the wire
};

struct LayoutOptions {
  std::set<std::uint8_t> factory_ids;  // replace these servos with factory-default ones
  int baud_register = -1;              // override every servo's baud (-1 = layout's)
  int return_delay = -1;               // override Return Delay Time register (-1 = layout's)
};

class Chain {
 public:
  // Builds the chain of a layout; throws std::invalid_argument with a clear message.
  Chain(const protocol::ArmLayout& layout, const LayoutOptions& options, std::uint64_t seed);

  // Handles one instruction packet that arrived with the port at `baud` bps.
  void handle(const protocol::PacketView& packet, std::uint32_t baud, std::vector<Reply>& out);
  // Advances every servo's motion model.
  void advance(double dt);

  std::vector<Servo>& servos() noexcept { return servos_; }
  Servo* find(std::uint8_t id) noexcept;
  Servo* find_hearing(std::uint8_t id, std::uint32_t baud) noexcept;
  Faults& faults() noexcept { return faults_; }
  const ChainStats& stats() const noexcept { return stats_; }
  const protocol::ArmLayout& layout() const noexcept { return *layout_; }

 private:
  bool hears(const Servo& s, std::uint32_t baud) const;
  // Who a status packet comes from: the servo as it was when the instruction arrived.
  struct ReplyFrom {
    std::uint8_t id;
    std::uint32_t delay_us;
    std::uint8_t alert;  // the Alert bit, or 0
  };
  void status(const Servo& s, std::uint8_t code, std::span<const std::uint8_t> data,
              std::vector<Reply>& out);
  void status_as(const ReplyFrom& from, std::uint8_t code, std::span<const std::uint8_t> data,
                 std::vector<Reply>& out);
  void emit(Reply r, std::vector<Reply>& out);
  void unicast(const protocol::PacketView& pk, std::uint32_t baud, std::vector<Reply>& out);
  void unicast_one(Servo& s, const protocol::PacketView& pk, std::uint32_t baud,
                   std::vector<Reply>& out);
  void sync_or_bulk_read(const protocol::PacketView& pk, std::uint32_t baud, bool bulk, bool fast,
                         std::vector<Reply>& out);
  void group_write(const protocol::PacketView& pk, std::uint32_t baud, bool bulk);
  void write_to(std::uint8_t id, std::uint16_t address, std::span<const std::uint8_t> data,
                std::uint32_t baud);

  const protocol::ArmLayout* layout_;
  std::vector<Servo> servos_;
  Faults faults_;
  ChainStats stats_;
  std::mt19937_64 rng_;
};

}  // namespace avaloha::fwsim
