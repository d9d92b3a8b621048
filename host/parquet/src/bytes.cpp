// Parquet's byte-level pieces: the level / index hybrid encoding, page codecs, Thrift over memory.
#include "bytes.hpp"

#include <snappy-c.h>
#include <thrift/protocol/TCompactProtocol.h>
#include <thrift/transport/TBufferTransports.h>
#include <zstd.h>

#include <memory>

namespace avaloha::parquet::detail {

namespace at = apache::thrift;

std::string encode_hybrid(const std::vector<std::uint32_t>& values, int width) {
  std::string out;
  const int bytes = (width + 7) / 8;
  for (std::size_t i = 0; i < values.size();) {
    std::size_t j = i;
    while (j < values.size() && values[j] == values[i])
      ++j;
    std::uint64_t header = static_cast<std::uint64_t>(j - i) << 1;
    while (header >= 0x80) {
      out.push_back(static_cast<char>((header & 0x7F) | 0x80));
      header >>= 7;
    }
    out.push_back(static_cast<char>(header));
    for (int b = 0; b < bytes; ++b)
      out.push_back(static_cast<char>((values[i] >> (8 * b)) & 0xFF));
    i = j;
  }
  return out;
}

std::vector<std::uint32_t> decode_hybrid(std::string_view in, int width, std::size_t count,
                                         const std::string& what) {
  if (width < 0 || width > 32)
    throw ParquetError(what + ": a bit width of " + std::to_string(width));
  std::vector<std::uint32_t> out;
  out.reserve(count);
  std::size_t pos = 0;
  const int bytes = (width + 7) / 8;
  while (out.size() < count) {
    std::uint64_t header = 0;
    for (int shift = 0;; shift += 7) {
      if (pos >= in.size() || shift > 63) throw ParquetError(what + ": the levels end early");
      const auto b = static_cast<std::uint8_t>(in[pos++]);
      header |= static_cast<std::uint64_t>(b & 0x7F) << shift;
      if (!(b & 0x80)) break;
    }
    if (header & 1) {  // bit-packed: (header >> 1) groups of 8 values
      // Its bytes must lie in the input, bounded by a division before any product is formed, so
      // no count can wrap. A run may promise more groups than values are still to come (DuckDB
      // pads its last run so): as Arrow's decoder does, the values past `count` are not read.
      const std::uint64_t groups = header >> 1;
      if (groups == 0) throw ParquetError(what + ": an empty bit-packed run");
      if (width > 0 && groups > (in.size() - pos) / static_cast<std::uint64_t>(width))
        throw ParquetError(what + ": the levels end early");
      const std::uint64_t nbytes = groups * static_cast<std::uint64_t>(width);
      const std::uint64_t left = count - out.size();
      const std::uint64_t take = groups > left / 8 + 1 ? left : std::min(groups * 8, left);
      std::uint64_t bitpos = 0;
      for (std::uint64_t v = 0; v < take; ++v) {
        std::uint32_t x = 0;
        for (int k = 0; k < width; ++k, ++bitpos) {
          const auto byte = static_cast<std::uint8_t>(in[pos + bitpos / 8]);
          x |= static_cast<std::uint32_t>((byte >> (bitpos % 8)) & 1u) << k;
        }
        out.push_back(x);
      }
      pos += static_cast<std::size_t>(nbytes);
    } else {  // RLE: a repeated value
      const std::uint64_t run = header >> 1;
      if (static_cast<std::size_t>(bytes) > in.size() - pos)
        throw ParquetError(what + ": the levels end early");
      std::uint32_t x = 0;
      for (int b = 0; b < bytes; ++b)
        x |= static_cast<std::uint32_t>(static_cast<std::uint8_t>(in[pos + b])) << (8 * b);
      pos += static_cast<std::size_t>(bytes);
      if (width < 32 && (x >> width) != 0)
        throw ParquetError(what + ": a value wider than its bit width");
      if (run == 0) throw ParquetError(what + ": an empty run");
      for (std::uint64_t k = 0; k < run && out.size() < count; ++k)
        out.push_back(x);
    }
  }
  return out;
}

std::string compress(std::string_view raw, Codec codec) {
  if (codec == Codec::kUncompressed) return std::string(raw);
  if (codec == Codec::kZstd) {
    std::string out(ZSTD_compressBound(raw.size()), '\0');
    const std::size_t n = ZSTD_compress(out.data(), out.size(), raw.data(), raw.size(), 3);
    if (ZSTD_isError(n)) throw ParquetError(std::string("zstd: ") + ZSTD_getErrorName(n));
    out.resize(n);
    return out;
  }
  std::size_t n = snappy_max_compressed_length(raw.size());
  std::string out(n, '\0');
  if (snappy_compress(raw.data(), raw.size(), out.data(), &n) != SNAPPY_OK)
    throw ParquetError("snappy could not compress a page");
  out.resize(n);
  return out;
}

std::string decompress(std::string_view data, fmt::CompressionCodec::type codec, std::size_t size,
                       const std::string& what) {
  // A page header's size is the file's claim: capped, so a damaged header cannot ask for any
  // amount of memory (pyarrow writes pages of about 1 MB; an image column's pages are larger).
  if (size > (std::size_t{1} << 30))
    throw ParquetError(what + ": a page of " + std::to_string(size) + " bytes");
  switch (codec) {
    case fmt::CompressionCodec::UNCOMPRESSED:
      if (data.size() != size) throw ParquetError(what + ": the page's sizes disagree");
      return std::string(data);
    case fmt::CompressionCodec::ZSTD: {
      std::string out(size, '\0');
      const std::size_t n = ZSTD_decompress(out.data(), size, data.data(), data.size());
      if (ZSTD_isError(n) || n != size) throw ParquetError(what + ": a damaged zstd page");
      return out;
    }
    case fmt::CompressionCodec::SNAPPY: {
      std::size_t n = 0;
      if (snappy_uncompressed_length(data.data(), data.size(), &n) != SNAPPY_OK || n != size)
        throw ParquetError(what + ": a damaged snappy page");
      std::string out(size, '\0');
      if (snappy_uncompress(data.data(), data.size(), out.data(), &n) != SNAPPY_OK || n != size)
        throw ParquetError(what + ": a damaged snappy page");
      return out;
    }
    default:
      throw ParquetError(what + ": compression " + fmt::to_string(codec) +
                         " is not read here (uncompressed, snappy and zstd are)");
  }
}

template <class T>
std::string serialize(const T& value) {
  auto buffer = std::make_shared<at::transport::TMemoryBuffer>();
  at::protocol::TCompactProtocolT<at::transport::TMemoryBuffer> protocol(buffer);
  value.write(&protocol);
  return buffer->getBufferAsString();
}

template <class T>
T deserialize(std::string_view in, std::size_t& pos, const std::string& what) {
  if (pos > in.size()) throw ParquetError(what + ": past the end of the file");
  auto buffer = std::make_shared<at::transport::TMemoryBuffer>(
      reinterpret_cast<std::uint8_t*>(const_cast<char*>(in.data() + pos)),
      static_cast<std::uint32_t>(std::min<std::size_t>(in.size() - pos, 0xFFFFFFFFu)),
      at::transport::TMemoryBuffer::OBSERVE);
  // A damaged footer must not ask for a billion schema elements or a 4 GB string.
  at::protocol::TCompactProtocolT<at::transport::TMemoryBuffer> protocol(buffer, 64 << 20, 1 << 17);
  T value;
  const std::uint32_t before = buffer->available_read();
  try {
    value.read(&protocol);
  } catch (const std::exception& e) {
    throw ParquetError(what + ": damaged Thrift metadata (" + e.what() + ")");
  }
  pos += before - buffer->available_read();
  return value;
}

template std::string serialize(const fmt::FileMetaData&);
template std::string serialize(const fmt::PageHeader&);
template fmt::FileMetaData deserialize(std::string_view, std::size_t&, const std::string&);
template fmt::PageHeader deserialize(std::string_view, std::size_t&, const std::string&);

}  // namespace avaloha::parquet::detail
