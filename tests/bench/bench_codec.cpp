// Codec cost per packet, next to the wire time of the same packet at 1 Mbps.
#include <benchmark/benchmark.h>

#include <array>
#include <vector>

#include "hal/serial_port.hpp"
#include "protocol/fast_reply.hpp"
#include "protocol/packet.hpp"
#include "protocol/parser.hpp"
#include "ratio_reporter.hpp"

namespace p = avaloha::protocol;

namespace {

double wire_ns(std::size_t bytes, std::uint32_t baud) {
  return static_cast<double>(avaloha::hal::wire_time(bytes, baud).count());
}

std::vector<std::uint8_t> ids_of(std::size_t n) {
  std::vector<std::uint8_t> ids(n);
  for (std::size_t i = 0; i < n; ++i)
    ids[i] = static_cast<std::uint8_t>(i + 1);
  return ids;
}

void BM_EncodeSyncWrite(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const auto ids = ids_of(n);
  std::vector<std::uint8_t> data(n * 4);
  std::array<std::uint8_t, p::kMaxPacketSize> buf{};
  std::size_t size = 0;
  std::uint32_t k = 0;
  for (auto _ : state) {
    p::put_le(std::span(data).first(4), 2048 + (k++ & 1023));
    size = p::encode_sync_write(buf, 116, 4, ids, data).size;
    benchmark::DoNotOptimize(buf.data());
  }
  state.counters["ref_wire_1M_ns"] = wire_ns(size, 1000000);
}

void BM_EncodeSyncRead(benchmark::State& state) {
  const auto ids = ids_of(static_cast<std::size_t>(state.range(0)));
  std::array<std::uint8_t, p::kMaxPacketSize> buf{};
  std::size_t size = 0;
  for (auto _ : state) {
    size = p::encode_sync_read(buf, 126, 10, ids).size;
    benchmark::DoNotOptimize(buf.data());
  }
  state.counters["ref_wire_1M_ns"] = wire_ns(size, 1000000);
}

void BM_ParseStatus(benchmark::State& state) {
  std::array<std::uint8_t, 64> pkt{};
  const std::uint8_t data[10] = {0x10, 0, 0x05, 0, 0, 0, 0x00, 0x08, 0, 0};
  const auto size = p::encode_status(pkt, 1, 0, data).size;
  p::PacketParser parser;
  for (auto _ : state) {
    std::span<const std::uint8_t> in(pkt.data(), size);
    auto ev = parser.next(in);
    benchmark::DoNotOptimize(ev);
    benchmark::DoNotOptimize(parser.packet().params.data());
  }
  state.counters["ref_wire_1M_ns"] = wire_ns(size, 1000000);
}

void BM_DecodeFastReply(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  std::vector<p::FastSegmentSpec> specs;
  for (std::size_t i = 0; i < n; ++i)
    specs.push_back({static_cast<std::uint8_t>(i + 1), 10});
  std::vector<std::uint8_t> raw(p::fast_reply_size(specs));
  std::size_t used = p::begin_fast_reply(raw, raw.size());
  const std::uint8_t d[10] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
  for (const auto& s : specs)
    used = p::append_fast_segment(raw, used, 0, s.id, d);
  std::vector<p::FastSegment> segs(n);
  for (auto _ : state) {
    auto r = p::decode_fast_reply(raw, specs, segs);
    benchmark::DoNotOptimize(r);
  }
  state.counters["ref_wire_1M_ns"] = wire_ns(raw.size(), 1000000);
}

}  // namespace

BENCHMARK(BM_EncodeSyncWrite)->Arg(9)->Arg(21);
BENCHMARK(BM_EncodeSyncRead)->Arg(9)->Arg(21);
BENCHMARK(BM_ParseStatus);
BENCHMARK(BM_DecodeFastReply)->Arg(9)->Arg(21);

AVALOHA_BENCHMARK_MAIN()
