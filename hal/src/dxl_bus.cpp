#include "hal/dxl_bus.hpp"

#include <cstdio>
#include <stdexcept>

#include <sstream>

#include <algorithm>
#include <cstring>

namespace avaloha::hal {

namespace p = avaloha::protocol;

const char* link_status_name(LinkStatus s) noexcept {
  switch (s) {
    case LinkStatus::kOk:
      return "ok";
    case LinkStatus::kTimeout:
      return "timeout";
    case LinkStatus::kCorrupt:
      return "corrupt";
    case LinkStatus::kPortLost:
      return "port lost";
    case LinkStatus::kTxFail:
      return "tx fail";
    case LinkStatus::kNotAttempted:
      return "not attempted";
  }
  return "?";
}

// ---- groups ----------------------------------------------------------------------------------

ReadGroup::ReadGroup(std::vector<std::uint8_t> ids, std::uint16_t address, std::uint16_t length,
                     bool fast)
    : ids_(std::move(ids)), address_(address), length_(length), fast_(fast) {
  storage_.assign(ids_.size() * length_, 0);
  replies_.resize(ids_.size());
  for (std::size_t i = 0; i < ids_.size(); ++i) {
    replies_[i].id = ids_[i];
    specs_.push_back({ids_[i], length_});
  }
  segments_.resize(ids_.size());
  raw_.assign(p::fast_reply_size(specs_), 0);
  const auto e = fast_ ? p::encode_fast_sync_read(tx_, address_, length_, ids_)
                       : p::encode_sync_read(tx_, address_, length_, ids_);
  tx_size_ = e.size;  // 0 (and every reply kTxFail) when the group is invalid
}

std::int32_t ReadGroup::value(std::size_t i, std::uint16_t address,
                              std::uint8_t size) const noexcept {
  const auto& r = replies_[i];
  if (!r.link_ok() || address < address_ || address + size > address_ + length_) return 0;
  return p::get_le_signed(r.data.subspan(address - address_, size));
}

std::size_t ReadGroup::reply_bytes() const noexcept {
  return fast_ ? p::fast_reply_bytes(ids_.size(), length_) : ids_.size() * p::status_bytes(length_);
}

WriteGroup::WriteGroup(std::vector<std::uint8_t> ids, std::uint16_t address, std::uint16_t length)
    : ids_(std::move(ids)), address_(address), length_(length) {
  data_.assign(ids_.size() * length_, 0);
}

void WriteGroup::set(std::size_t i, std::int32_t value) noexcept {
  if (i >= ids_.size()) return;
  p::put_le(std::span(data_).subspan(i * length_, std::min<std::size_t>(length_, 4)),
            static_cast<std::uint32_t>(value));
}

// ---- bus -------------------------------------------------------------------------------------

Expected<DxlBus, PortError> DxlBus::open(const BusConfig& config) {
  PortOptions opts = config.port;
  opts.baud = config.baud;
  auto port = SerialPort::open(config.path, opts);
  if (!port) return unexpected(port.error());
  return DxlBus(config, std::move(port.value()));
}

std::chrono::nanoseconds DxlBus::timeout_for(std::size_t tx_bytes, std::size_t rx_bytes,
                                             std::size_t replies) const noexcept {
  const auto& t = config_.timing;
  const auto per_reply = t.return_delay + t.turnaround;
  return wire_time(tx_bytes + rx_bytes, std::max<std::uint32_t>(port_.baud(), 1)) +
         per_reply * static_cast<long>(replies) + t.adapter_latency + t.margin;
}

void DxlBus::reset_counters() noexcept {
  servo_counters_ = {};
  counters_ = {};
}

PortErrorKind DxlBus::set_baud(std::uint32_t baud) noexcept {
  const auto e = port_.set_baud(baud);
  if (e == PortErrorKind::kNone) config_.baud = baud;
  return e;
}

void DxlBus::lose_port() noexcept {
  if (!port_lost_) ++counters_.port_lost;
  port_lost_ = true;
}

bool DxlBus::reconnect() noexcept {
  last_reconnect_ = MonoClock::now();
  PortOptions opts = config_.port;
  opts.baud = config_.baud;
  port_.close();
  auto fresh = SerialPort::open(config_.path, opts);
  if (!fresh) return false;
  port_ = std::move(fresh.value());
  port_lost_ = false;
  parser_.reset();
  ++counters_.reconnects;
  return true;
}

bool DxlBus::begin_request() noexcept {
  if (port_lost_) {
    // Retry the device at most every 100 ms so a missing adapter costs the loop little.
    if (MonoClock::now() - last_reconnect_ < std::chrono::milliseconds(100)) return false;
    if (!reconnect()) return false;
  }
  counters_.late_bytes += port_.drain_input();
  parser_.reset();
  ++counters_.transactions;
  return true;
}

bool DxlBus::send_request(std::span<const std::uint8_t> packet, TransactionSummary& s) noexcept {
  const auto deadline =
      MonoClock::now() + wire_time(packet.size(), port_.baud()) + config_.timing.margin;
  const auto e = port_.write_all(packet, deadline);
  if (e == PortErrorKind::kNone) {
    counters_.tx_bytes += packet.size();
    return true;
  }
  if (e == PortErrorKind::kVanished) {
    lose_port();
    s.port_lost = true;
  }
  return false;
}

void DxlBus::account(const ServoReply& r, TransactionSummary& s) noexcept {
  auto& c = servo_counters_[std::min<std::uint8_t>(r.id, p::kMaxId)];
  switch (r.link) {
    case LinkStatus::kOk:
      if (r.servo_error() || r.alert()) {
        ++s.servo_errors;
        if (r.servo_error()) ++c.servo_error;
        if (r.alert()) ++c.alert;
      } else {
        ++s.ok;
        ++c.ok;
      }
      return;
    case LinkStatus::kTimeout:
      ++c.timeout;
      break;
    case LinkStatus::kCorrupt:
      ++c.corrupt;
      break;
    case LinkStatus::kPortLost:
      ++c.port_lost;
      break;
    default:
      break;
  }
  ++s.link_errors;
}

TransactionSummary DxlBus::write(WriteGroup& g) noexcept {
  TransactionSummary s;
  const auto t0 = MonoClock::now();
  if (!begin_request()) {
    s.port_lost = true;
    s.link_errors = g.ids_.size();
    return s;
  }
  const auto e = p::encode_sync_write(g.tx_, g.address_, g.length_, g.ids_, g.data_);
  if (!e || !send_request({g.tx_.data(), e.size}, s)) s.link_errors = g.ids_.size();
  s.elapsed = MonoClock::now() - t0;
  return s;
}

TransactionSummary DxlBus::read(ReadGroup& g) noexcept {
  TransactionSummary s;
  const auto t0 = MonoClock::now();
  for (auto& r : g.replies_) {
    r.link = LinkStatus::kNotAttempted;
    r.error = 0;
    r.data = {};
  }
  const bool up = begin_request();
  if (!up || g.tx_size_ == 0 || !send_request({g.tx_.data(), g.tx_size_}, s)) {
    const LinkStatus why = g.tx_size_ == 0       ? LinkStatus::kTxFail
                           : (!up || port_lost_) ? LinkStatus::kPortLost
                                                 : LinkStatus::kTxFail;
    for (auto& r : g.replies_) {
      r.link = why;
      account(r, s);
    }
    s.port_lost = port_lost_;
    s.elapsed = MonoClock::now() - t0;
    return s;
  }
  const auto deadline = MonoClock::now() + timeout_for(g.tx_size_, g.reply_bytes(), g.ids_.size());
  if (g.fast_) {
    receive_fast(g, deadline, s);
  } else {
    receive_statuses(g, deadline, s);
  }
  for (const auto& r : g.replies_)
    account(r, s);
  s.elapsed = MonoClock::now() - t0;
  return s;
}

TransactionSummary DxlBus::transact(WriteGroup& w, ReadGroup& r) noexcept {
  const auto t0 = MonoClock::now();
  const auto ws = write(w);
  auto rs = read(r);
  rs.link_errors += ws.link_errors;
  rs.port_lost = rs.port_lost || ws.port_lost;
  rs.elapsed = MonoClock::now() - t0;
  return rs;
}

template <class OnEvent>
bool DxlBus::pump(MonoTime deadline, OnEvent&& on_event) noexcept {
  for (;;) {
    const auto rr = port_.read_some(rx_, deadline);
    if (rr.error == PortErrorKind::kVanished) {
      lose_port();
      return false;
    }
    if (rr.error != PortErrorKind::kNone) return true;  // deadline
    counters_.rx_bytes += rr.bytes;
    std::span<const std::uint8_t> in(rx_.data(), rr.bytes);
    for (auto ev = parser_.next(in); ev != p::ParseEvent::kNone; ev = parser_.next(in)) {
      if (on_event(ev, parser_.packet())) return true;
    }
  }
}

void DxlBus::receive_statuses(ReadGroup& g, MonoTime deadline, TransactionSummary& s) noexcept {
  const std::size_t n = g.ids_.size();
  std::size_t answered = 0;
  std::size_t rejected = 0;
  for (auto& r : g.replies_)
    r.link = LinkStatus::kTimeout;
  // Stop early once every servo is accounted for, good or bad: no need to sit out the timeout.
  s.port_lost = !pump(deadline, [&](p::ParseEvent ev, const p::PacketView& pk) {
    if (ev != p::ParseEvent::kPacket) {
      ++rejected;
    } else {
      std::size_t i = 0;
      while (i < n && g.ids_[i] != pk.id)
        ++i;
      if (i == n || g.replies_[i].link != LinkStatus::kTimeout) {
        ++counters_.stray_packets;
        return false;
      }
      auto& r = g.replies_[i];
      r.error = pk.error();
      const auto data = pk.data();
      auto dst = std::span(g.storage_).subspan(i * g.length_, g.length_);
      if (data.size() == g.length_) {
        std::memcpy(dst.data(), data.data(), g.length_);
        r.data = dst;
        r.link = LinkStatus::kOk;
      } else if (data.empty() && (pk.error() & 0x7F) != 0) {
        r.link = LinkStatus::kOk;  // an error status carries no data
      } else {
        r.link = LinkStatus::kCorrupt;
      }
      ++answered;
    }
    return answered + rejected >= n;
  });
  const bool garbled = rejected > 0 || parser_.pending() > 0;
  for (auto& r : g.replies_) {
    if (r.link == LinkStatus::kTimeout) {
      r.link = s.port_lost ? LinkStatus::kPortLost
                           : (garbled ? LinkStatus::kCorrupt : LinkStatus::kTimeout);
    }
  }
}

void DxlBus::receive_fast(ReadGroup& g, MonoTime deadline, TransactionSummary& s) noexcept {
  const std::size_t want = g.raw_.size();
  std::size_t have = 0;
  static constexpr std::uint8_t kHead[5] = {0xFF, 0xFF, 0xFD, 0x00, p::kBroadcastId};
  while (have < want) {
    const auto rr = port_.read_some(std::span(g.raw_).subspan(have), deadline);
    if (rr.error == PortErrorKind::kVanished) {
      lose_port();
      s.port_lost = true;
      break;
    }
    if (rr.error != PortErrorKind::kNone) break;
    counters_.rx_bytes += rr.bytes;
    have += rr.bytes;
    // Drop anything before the header so the segments line up.
    std::size_t start = 0;
    while (start < have) {
      const std::size_t k = std::min<std::size_t>(have - start, 5);
      if (std::memcmp(g.raw_.data() + start, kHead, k) == 0) break;
      ++start;
    }
    if (start > 0) {
      std::memmove(g.raw_.data(), g.raw_.data() + start, have - start);
      have -= start;
    }
  }
  const auto res = p::decode_fast_reply(std::span(g.raw_).first(have), g.specs_, g.segments_);
  for (std::size_t i = 0; i < g.ids_.size(); ++i) {
    auto& r = g.replies_[i];
    const auto& seg = g.segments_[i];
    if (res.error != p::FastReplyError::kNone &&
        res.error != p::FastReplyError::kIncompleteHeader) {
      r.link = LinkStatus::kCorrupt;
      continue;
    }
    switch (seg.status) {
      case p::SegmentStatus::kOk: {
        auto dst = std::span(g.storage_).subspan(i * g.length_, g.length_);
        std::memcpy(dst.data(), seg.data.data(), g.length_);
        r.data = dst;
        r.error = seg.error;
        r.link = LinkStatus::kOk;
        break;
      }
      case p::SegmentStatus::kMissing:
        r.link = s.port_lost ? LinkStatus::kPortLost : LinkStatus::kTimeout;
        break;
      case p::SegmentStatus::kBadCrc:
      case p::SegmentStatus::kWrongId:
        r.link = LinkStatus::kCorrupt;
        break;
    }
  }
}

ServoReply DxlBus::unicast(std::span<const std::uint8_t> packet, std::uint8_t id,
                           std::size_t expected_data) noexcept {
  ServoReply r;
  r.id = id;
  TransactionSummary s;
  if (!begin_request()) {
    r.link = LinkStatus::kPortLost;
    return r;
  }
  if (!send_request(packet, s)) {
    r.link = port_lost_ ? LinkStatus::kPortLost : LinkStatus::kTxFail;
    account(r, s);
    return r;
  }
  const auto deadline =
      MonoClock::now() + timeout_for(packet.size(), p::status_bytes(expected_data), 1);
  r.link = LinkStatus::kTimeout;
  bool garbled = false;
  const bool up = pump(deadline, [&](p::ParseEvent ev, const p::PacketView& pk) {
    if (ev != p::ParseEvent::kPacket) {
      garbled = true;
      return false;
    }
    if (pk.id != id) {
      ++counters_.stray_packets;
      return false;
    }
    const auto data = pk.data();
    std::memcpy(single_data_.data(), data.data(), data.size());
    r.data = {single_data_.data(), data.size()};
    r.error = pk.error();
    r.link = LinkStatus::kOk;
    return true;
  });
  if (!up) {
    r.link = LinkStatus::kPortLost;
  } else if (r.link == LinkStatus::kTimeout && (garbled || parser_.pending() > 0)) {
    r.link = LinkStatus::kCorrupt;
  }
  account(r, s);
  return r;
}

PingReply DxlBus::ping(std::uint8_t id) noexcept {
  PingReply out;
  out.id = id;
  const auto e = p::encode_ping(tx_, id);
  if (!e) {
    out.link = LinkStatus::kTxFail;
    return out;
  }
  const auto r = unicast({tx_.data(), e.size}, id, 3);
  out.link = r.link;
  out.error = r.error;
  if (r.link_ok() && r.data.size() == 3) {
    out.model = static_cast<std::uint16_t>(r.data[0] | (r.data[1] << 8));
    out.firmware = r.data[2];
  } else if (r.link_ok()) {
    out.link = LinkStatus::kCorrupt;
  }
  return out;
}

std::size_t DxlBus::broadcast_ping(std::span<PingReply> out,
                                   std::chrono::milliseconds window) noexcept {
  const auto e = p::encode_ping(tx_, p::kBroadcastId);
  TransactionSummary s;
  if (!e || !begin_request() || !send_request({tx_.data(), e.size}, s)) return 0;
  const auto deadline = MonoClock::now() + window;
  std::size_t n = 0;
  if (out.empty()) return 0;
  pump(deadline, [&](p::ParseEvent ev, const p::PacketView& pk) {
    const auto d = pk.data();
    if (ev == p::ParseEvent::kPacket && d.size() == 3) {
      out[n++] = PingReply{pk.id, LinkStatus::kOk, pk.error(),
                           static_cast<std::uint16_t>(d[0] | (d[1] << 8)), d[2]};
    }
    return n >= out.size();
  });
  return n;
}

ServoReply DxlBus::read(std::uint8_t id, std::uint16_t address, std::uint16_t length) noexcept {
  const auto e = p::encode_read(tx_, id, address, length);
  if (!e) return ServoReply{id, LinkStatus::kTxFail, 0, {}};
  auto r = unicast({tx_.data(), e.size}, id, length);
  if (r.link_ok() && !r.servo_error() && r.data.size() != length) r.link = LinkStatus::kCorrupt;
  return r;
}

ServoReply DxlBus::write(std::uint8_t id, std::uint16_t address,
                         std::span<const std::uint8_t> data) noexcept {
  const auto e = p::encode_write(tx_, id, address, data);
  if (!e) return ServoReply{id, LinkStatus::kTxFail, 0, {}};
  return unicast({tx_.data(), e.size}, id, 0);
}

ServoReply DxlBus::write_value(std::uint8_t id, std::uint16_t address, std::uint8_t size,
                               std::int32_t value) noexcept {
  std::uint8_t b[4] = {};
  p::put_le(std::span(b, size), static_cast<std::uint32_t>(value));
  return write(id, address, std::span<const std::uint8_t>(b, size));
}

ServoReply DxlBus::reboot(std::uint8_t id) noexcept {
  const auto e = p::encode_reboot(tx_, id);
  if (!e) return ServoReply{id, LinkStatus::kTxFail, 0, {}};
  return unicast({tx_.data(), e.size}, id, 0);
}

std::optional<std::chrono::nanoseconds> DxlBus::wait_until_answers(
    std::uint8_t id, std::chrono::milliseconds bound) noexcept {
  const auto t0 = MonoClock::now();
  while (MonoClock::now() - t0 < bound) {
    if (ping(id).link == LinkStatus::kOk) return MonoClock::now() - t0;
  }
  return std::nullopt;
}

ServoReply DxlBus::factory_reset(std::uint8_t id, p::ResetOption option) noexcept {
  const auto e = p::encode_factory_reset(tx_, id, option);
  if (!e) return ServoReply{id, LinkStatus::kTxFail, 0, {}};
  return unicast({tx_.data(), e.size}, id, 0);
}

LinkStatus DxlBus::send(std::span<const std::uint8_t> packet) noexcept {
  TransactionSummary s;
  if (!begin_request()) return LinkStatus::kPortLost;
  if (!send_request(packet, s)) return port_lost_ ? LinkStatus::kPortLost : LinkStatus::kTxFail;
  return LinkStatus::kOk;
}

std::string describe_failure(const ServoReply& r, std::uint32_t baud) {
  std::ostringstream s;
  s << "ID " << int{r.id} << ": ";
  switch (r.link) {
    case LinkStatus::kTimeout:
      s << "no reply at " << baud
        << " bps; check power, the ID and the baud rate (avaloha dxl scan)";
      break;
    case LinkStatus::kCorrupt:
      s << "garbled reply; check the cable and the baud rate";
      break;
    case LinkStatus::kPortLost:
      s << "the adapter went away (USB unplugged?)";
      break;
    case LinkStatus::kTxFail:
      s << "could not send the request";
      break;
    case LinkStatus::kNotAttempted:
      s << "the bus is down";
      break;
    case LinkStatus::kOk:
      if (r.servo_error()) {
        s << "the servo refused: " << protocol::status_error_name(r.error);
        if ((r.error & 0x7F) == static_cast<std::uint8_t>(protocol::StatusError::kAccessError)) {
          s << " (read-only register, or an EEPROM register while torque is on: write "
               "torque_enable 0 first)";
        }
      }
      if (r.alert()) {
        s << (r.servo_error() ? "; " : "")
          << "hardware error flagged (read hardware_error_status; "
             "only a reboot clears it)";
      }
      break;
  }
  return s.str();
}

BusConfig bus_config(const std::string& path, std::uint32_t baud, double margin_ms,
                     double latency_ms, double return_delay_us) {
  auto check = [](double v, double hi, const char* flag, const char* unit) {
    if (v >= 0 && v <= hi) return;  // false for NaN too
    char text[64];
    std::snprintf(text, sizeof text, "%s %g: give %s in 0..%g", flag, v, unit, hi);
    throw std::invalid_argument(text);
  };
  check(margin_ms, 10'000, "--margin-ms", "milliseconds");
  check(latency_ms, 1'000, "--latency-ms", "milliseconds");
  check(return_delay_us, 508, "return delay", "microseconds");
  BusConfig cfg;
  cfg.path = path;
  cfg.baud = baud;
  cfg.timing.margin = std::chrono::microseconds(static_cast<long>(margin_ms * 1000));
  cfg.timing.adapter_latency = std::chrono::microseconds(static_cast<long>(latency_ms * 1000));
  cfg.timing.return_delay = std::chrono::microseconds(static_cast<long>(return_delay_us));
  return cfg;
}

std::string latency_timer_warning(DxlBus& bus) {
  const int lt = bus.port().latency_timer_ms();
  if (lt <= 1) return "";
  return "warning: " + bus.port().path() + " has an FTDI latency timer of " + std::to_string(lt) +
         " ms; every reply waits that long. Install tools/udev/99-avaloha-dxl.rules (sets it to "
         "1 ms).";
}

}  // namespace avaloha::hal
