#include "fwsim/chain.hpp"

#include <algorithm>
#include <stdexcept>

#include "protocol/fast_reply.hpp"
#include "protocol/packet.hpp"

namespace avaloha::fwsim {

namespace p = avaloha::protocol;
using p::Instruction;

namespace {
constexpr std::uint8_t kOk = 0;
std::uint8_t err(p::StatusError e) {
  return static_cast<std::uint8_t>(e);
}
std::uint16_t u16(std::span<const std::uint8_t> b, std::size_t at) {
  return static_cast<std::uint16_t>(b[at] | (b[at + 1] << 8));
}
}  // namespace

bool FaultTrigger::fire(std::mt19937_64& rng) {
  if (skip > 0 && active()) {
    --skip;
    return false;
  }
  if (remaining != 0) {
    if (remaining > 0) --remaining;
    return true;
  }
  if (rate > 0.0) return std::uniform_real_distribution<double>(0.0, 1.0)(rng) < rate;
  return false;
}

Chain::Chain(const p::ArmLayout& layout, const LayoutOptions& options, std::uint64_t seed)
    : layout_(&layout), rng_(seed) {
  for (const auto& slot : layout.servos) {
    const auto* model = p::find_model(slot.model);
    if (model == nullptr) throw std::invalid_argument("layout names an unknown servo model");
    ServoSetup setup;
    setup.id = slot.id;
    setup.baud_register = static_cast<std::uint8_t>(
        options.baud_register >= 0 ? options.baud_register : layout.baud_register);
    setup.return_delay = static_cast<std::uint8_t>(options.return_delay >= 0 ? options.return_delay
                                                                             : layout.return_delay);
    setup.drive_mode = slot.drive_mode;
    setup.secondary_id = slot.secondary_id;
    setup.min_position = slot.min_position;
    setup.max_position = slot.max_position;
    setup.velocity_limit = layout.velocity_limit;
    setup.factory_default = options.factory_ids.count(slot.id) > 0;
    servos_.emplace_back(*model, setup);
  }
  for (auto id : options.factory_ids) {
    if (p::find_slot(layout, id) == nullptr) {
      throw std::invalid_argument("factory=" + std::to_string(id) + ": layout " +
                                  std::string(layout.name) + " has no servo with that ID");
    }
  }
}

Servo* Chain::find_hearing(std::uint8_t id, std::uint32_t baud) noexcept {
  // Two servos may share an ID at different speeds (a replacement at factory settings).
  for (auto& s : servos_) {
    if (s.id() == id && hears(s, baud)) return &s;
  }
  return nullptr;
}

Servo* Chain::find(std::uint8_t id) noexcept {
  for (auto& s : servos_) {
    if (s.id() == id) return &s;
  }
  return nullptr;
}

bool Chain::hears(const Servo& s, std::uint32_t baud) const {
  if (faults_.silent.count(s.id()) > 0 || s.booting()) return false;
  return p::baud_from_register(s.baud_register()) == baud;
}

void Chain::advance(double dt) {
  // Substeps of 1 ms keep the profile smooth; at most 200 per call so that a slow host (or a
  // sanitizer build) cannot make the model cost more than the time it simulates.
  if (dt <= 0.0) return;
  const double h = std::max(1e-3, dt / 200.0);
  while (dt > 0.0) {
    const double step = std::min(dt, h);
    for (auto& s : servos_)
      s.step(step);
    dt -= step;
  }
  for (auto& s : servos_)
    s.update_present();
}

void Chain::emit(Reply r, std::vector<Reply>& out) {
  if (faults_.drop.fire(rng_)) {
    ++stats_.dropped;
    return;
  }
  if (faults_.corrupt.fire(rng_) && !r.bytes.empty()) {
    r.bytes.back() ^= 0xA5;
    ++stats_.corrupted;
  }
  if (faults_.garbage.fire(rng_)) {
    std::vector<std::uint8_t> g(faults_.garbage_bytes);
    for (auto& b : g)
      b = static_cast<std::uint8_t>(rng_() % 0xFD);
    r.bytes.insert(r.bytes.begin(), g.begin(), g.end());
    ++stats_.garbage;
  }
  if (faults_.delay.fire(rng_)) {
    r.delay_us += faults_.delay_ms * 1000;
    ++stats_.delayed;
  }
  ++stats_.replies;
  out.push_back(std::move(r));
}

void Chain::status(const Servo& s, std::uint8_t code, std::span<const std::uint8_t> data,
                   std::vector<Reply>& out) {
  status_as({s.id(), s.return_delay_us(), s.status_error(0)}, code, data, out);
}

void Chain::status_as(const ReplyFrom& from, std::uint8_t code, std::span<const std::uint8_t> data,
                      std::vector<Reply>& out) {
  Reply r;
  r.delay_us = from.delay_us;
  r.bytes.resize(p::kMaxPacketSize);
  const auto e =
      p::encode_status(r.bytes, from.id, static_cast<std::uint8_t>(from.alert | code), data);
  r.bytes.resize(e.size);
  emit(std::move(r), out);
}

void Chain::handle(const p::PacketView& pk, std::uint32_t baud, std::vector<Reply>& out) {
  ++stats_.instructions;
  bool heard = false;
  for (auto& s : servos_) {
    if (hears(s, baud)) {
      s.note_instruction();
      heard = true;
    }
  }
  if (!heard) {
    ++stats_.wrong_baud;
    return;
  }
  if (pk.is_status()) return;  // another servo's status: nothing to do
  const auto ins = static_cast<Instruction>(pk.instruction);
  switch (ins) {
    case Instruction::kSyncRead:
      sync_or_bulk_read(pk, baud, false, false, out);
      return;
    case Instruction::kFastSyncRead:
      sync_or_bulk_read(pk, baud, false, true, out);
      return;
    case Instruction::kBulkRead:
      sync_or_bulk_read(pk, baud, true, false, out);
      return;
    case Instruction::kFastBulkRead:
      sync_or_bulk_read(pk, baud, true, true, out);
      return;
    case Instruction::kSyncWrite:
      group_write(pk, baud, false);
      return;
    case Instruction::kBulkWrite:
      group_write(pk, baud, true);
      return;
    default:
      unicast(pk, baud, out);
      return;
  }
}

void Chain::write_to(std::uint8_t id, std::uint16_t address, std::span<const std::uint8_t> data,
                     std::uint32_t baud) {
  for (auto& s : servos_) {
    if (!hears(s, baud)) continue;
    if (s.id() == id) {
      s.write(address, data, false);
    } else if (s.secondary_id() == id) {
      s.write(address, data, true);  // RAM only, never answers
    }
  }
}

void Chain::group_write(const p::PacketView& pk, std::uint32_t baud, bool bulk) {
  if (pk.id != p::kBroadcastId) return;
  const auto prm = pk.params;
  if (!bulk) {
    if (prm.size() < 4) return;
    const auto address = u16(prm, 0);
    const auto length = u16(prm, 2);
    if (length == 0) return;
    for (std::size_t off = 4; off + 1 + length <= prm.size(); off += 1 + length) {
      write_to(prm[off], address, prm.subspan(off + 1, length), baud);
    }
    return;
  }
  for (std::size_t off = 0; off + 5 <= prm.size();) {
    const auto id = prm[off];
    const auto address = u16(prm, off + 1);
    const auto length = u16(prm, off + 3);
    if (off + 5 + length > prm.size()) break;
    write_to(id, address, prm.subspan(off + 5, length), baud);
    off += 5 + length;
  }
}

void Chain::sync_or_bulk_read(const p::PacketView& pk, std::uint32_t baud, bool bulk, bool fast,
                              std::vector<Reply>& out) {
  if (pk.id != p::kBroadcastId) return;
  struct Item {
    std::uint8_t id;
    std::uint16_t address;
    std::uint16_t length;
  };
  std::vector<Item> items;
  const auto prm = pk.params;
  if (!bulk) {
    if (prm.size() < 5) return;
    const auto address = u16(prm, 0);
    const auto length = u16(prm, 2);
    for (std::size_t i = 4; i < prm.size(); ++i)
      items.push_back({prm[i], address, length});
  } else {
    for (std::size_t off = 0; off + 5 <= prm.size(); off += 5) {
      items.push_back({prm[off], u16(prm, off + 1), u16(prm, off + 3)});
    }
  }
  std::vector<std::uint8_t> data;
  if (!fast) {
    for (const auto& it : items) {
      Servo* s = find_hearing(it.id, baud);
      if (s == nullptr || s->status_return_level() < 1) continue;
      data.assign(it.length, 0);
      const auto code = s->read(it.address, it.length, data);
      status(*s, code,
             code == kOk ? std::span<const std::uint8_t>(data) : std::span<const std::uint8_t>{},
             out);
    }
    return;
  }
  // One packet that each servo extends with its segment; a missing servo ends it there.
  std::vector<p::FastSegmentSpec> specs;
  for (const auto& it : items)
    specs.push_back({it.id, it.length});
  if (p::fast_reply_size(specs) > p::kMaxPacketSize) {
    ++stats_.oversized;  // no servo buffers a reply that large
    return;
  }
  Reply r;
  r.bytes.resize(p::fast_reply_size(specs));
  std::size_t used = p::begin_fast_reply(r.bytes, r.bytes.size());
  bool first = true;
  for (const auto& it : items) {
    Servo* s = find_hearing(it.id, baud);
    if (s == nullptr) break;
    if (first) r.delay_us = s->return_delay_us();
    first = false;
    data.assign(it.length, 0);
    const auto code = s->read(it.address, it.length, data);
    used = p::append_fast_segment(r.bytes, used, s->status_error(code), s->id(), data);
  }
  if (first) return;  // the first servo starts the packet; without it nothing is sent
  r.bytes.resize(used);
  emit(std::move(r), out);
}

void Chain::unicast(const p::PacketView& pk, std::uint32_t baud, std::vector<Reply>& out) {
  const auto ins = static_cast<Instruction>(pk.instruction);
  const auto prm = pk.params;
  if (pk.id == p::kBroadcastId) {
    // Broadcast: everyone executes; only Ping answers, in ID order.
    std::vector<Servo*> order;
    for (auto& s : servos_) {
      if (hears(s, baud)) order.push_back(&s);
    }
    std::sort(order.begin(), order.end(), [](Servo* a, Servo* b) { return a->id() < b->id(); });
    for (Servo* s : order) {
      switch (ins) {
        case Instruction::kPing: {
          const std::uint8_t d[3] = {static_cast<std::uint8_t>(s->model().number & 0xFF),
                                     static_cast<std::uint8_t>(s->model().number >> 8), 46};
          status(*s, kOk, d, out);
          break;
        }
        case Instruction::kWrite:
          if (prm.size() > 2) s->write(u16(prm, 0), prm.subspan(2), false);
          break;
        case Instruction::kAction:
          s->action();
          break;
        case Instruction::kReboot:
          s->reboot();
          break;
        case Instruction::kFactoryReset:
          if (!prm.empty() && prm[0] != 0xFF) s->factory_reset(prm[0]);
          break;
        default:
          break;
      }
    }
    return;
  }
  Servo* s = find_hearing(pk.id, baud);
  if (s == nullptr) {
    // Addressed through a Secondary ID: execute RAM writes silently.
    if (ins == Instruction::kWrite && prm.size() > 2)
      write_to(pk.id, u16(prm, 0), prm.subspan(2), baud);
    return;
  }
  // Two servos on one ID (a bare ID write, a replacement not renumbered) both execute and both
  // answer at once: on the half-duplex wire their replies collide into bytes no CRC accepts.
  std::vector<Servo*> same;
  for (auto& other : servos_)
    if (other.id() == pk.id && hears(other, baud)) same.push_back(&other);
  if (same.size() > 1) {
    std::vector<Reply> each;
    for (Servo* one : same)
      unicast_one(*one, pk, baud, each);
    if (each.empty()) return;
    Reply wire = each.front();
    for (std::size_t k = 1; k < each.size(); ++k) {
      wire.delay_us = std::min(wire.delay_us, each[k].delay_us);
      wire.bytes.resize(std::max(wire.bytes.size(), each[k].bytes.size()), 0xFF);
      for (std::size_t b = 0; b < each[k].bytes.size(); ++b)
        wire.bytes[b] &= each[k].bytes[b];  // a driven 0 wins over an idle 1
    }
    // Identical packets would survive the AND; real ones never line up to the bit.
    if (each.size() > 1 && wire.bytes.size() > 2) {
      wire.bytes[wire.bytes.size() - 2] ^= 0x5A;
      ++stats_.collisions;
    }
    out.push_back(std::move(wire));
    return;
  }
  unicast_one(*s, pk, baud, out);
}

void Chain::unicast_one(Servo& servo, const p::PacketView& pk, std::uint32_t baud,
                        std::vector<Reply>& out) {
  Servo* s = &servo;
  const auto ins = static_cast<Instruction>(pk.instruction);
  const auto prm = pk.params;
  const bool answer_all = s->status_return_level() >= 2;
  std::vector<std::uint8_t> data;
  switch (ins) {
    case Instruction::kPing: {
      const std::uint8_t d[3] = {static_cast<std::uint8_t>(s->model().number & 0xFF),
                                 static_cast<std::uint8_t>(s->model().number >> 8), 46};
      status(*s, kOk, d, out);
      return;
    }
    case Instruction::kRead: {
      if (s->status_return_level() < 1) return;
      if (prm.size() != 4) {
        status(*s, err(p::StatusError::kDataLengthError), {}, out);
        return;
      }
      data.assign(u16(prm, 2), 0);
      const auto code = s->read(u16(prm, 0), u16(prm, 2), data);
      status(*s, code,
             code == kOk ? std::span<const std::uint8_t>(data) : std::span<const std::uint8_t>{},
             out);
      return;
    }
    case Instruction::kWrite:
    case Instruction::kRegWrite: {
      std::uint8_t code = err(p::StatusError::kDataLengthError);
      // The reply comes from the servo as addressed, even when the write changes its ID.
      const ReplyFrom from{s->id(), s->return_delay_us(), s->status_error(0)};
      if (prm.size() > 2) {
        code = ins == Instruction::kWrite ? s->write(u16(prm, 0), prm.subspan(2), false)
                                          : s->reg_write(u16(prm, 0), prm.subspan(2));
        // Shadows listening on this ID as their Secondary ID execute it too, silently.
        if (ins == Instruction::kWrite) {
          for (auto& other : servos_) {
            if (&other != s && other.secondary_id() == pk.id && hears(other, baud)) {
              other.write(u16(prm, 0), prm.subspan(2), true);
            }
          }
        }
      }
      if (answer_all) status_as(from, code, {}, out);
      return;
    }
    case Instruction::kAction: {
      const auto code = s->action();
      if (answer_all) status(*s, code, {}, out);
      return;
    }
    case Instruction::kReboot:
      if (answer_all) status(*s, kOk, {}, out);
      s->reboot();
      return;
    case Instruction::kFactoryReset: {
      const ReplyFrom from{s->id(), s->return_delay_us(), s->status_error(0)};
      const auto code =
          prm.size() == 1 ? s->factory_reset(prm[0]) : err(p::StatusError::kDataLengthError);
      if (answer_all) status_as(from, code, {}, out);
      return;
    }
    case Instruction::kClear: {
      static constexpr std::uint8_t kMagic[5] = {0x01, 0x44, 0x58, 0x4C, 0x22};
      std::uint8_t code = err(p::StatusError::kInstructionError);
      if (prm.size() == 5 && std::equal(prm.begin(), prm.end(), kMagic)) {
        std::uint8_t moving = 0;
        s->read(p::reg::kMoving, 1, std::span(&moving, 1));
        code = moving ? err(p::StatusError::kResultFail) : kOk;
      }
      if (answer_all) status(*s, code, {}, out);
      return;
    }
    case Instruction::kControlTableBackup: {
      static constexpr std::uint8_t kCtrl[4] = {0x43, 0x54, 0x52, 0x4C};
      std::uint8_t code = err(p::StatusError::kInstructionError);
      if (prm.size() == 5 && std::equal(prm.begin() + 1, prm.end(), kCtrl))
        code = s->backup(prm[0]);
      if (answer_all) status(*s, code, {}, out);
      return;
    }
    default:
      status(*s, err(p::StatusError::kInstructionError), {}, out);
      return;
  }
}

}  // namespace avaloha::fwsim
