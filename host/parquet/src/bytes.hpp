// Parquet's byte-level pieces shared by the reader and the writer: little-endian values, the
// RLE / bit-packed hybrid of levels and dictionary indices, page compression, and Thrift's compact
// protocol over memory (with the container limits that keep a damaged footer from allocating).
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "parquet/parquet.hpp"
#include "parquet_types.h"

namespace avaloha::parquet::detail {

namespace fmt = avaloha::parquet::format;

// The bits a level or index of at most `max_value` takes.
inline int bit_width(std::uint64_t max_value) {
  int w = 0;
  while (max_value > 0) {
    ++w;
    max_value >>= 1;
  }
  return w;
}

template <class T>
void put_le(std::string& out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));  // x86-64 and aarch64 are little-endian, as Parquet
  out.append(b, sizeof(T));
}

// RLE runs only (a valid hybrid encoding): each run a ULEB128 header (count << 1) and the value in
// ceil(width / 8) bytes.
std::string encode_hybrid(const std::vector<std::uint32_t>& values, int width);
// Decodes `count` values of the hybrid encoding (RLE and bit-packed runs). Throws ParquetError
// (`what` names the stream) when the bytes end first or a value is out of width.
std::vector<std::uint32_t> decode_hybrid(std::string_view in, int width, std::size_t count,
                                         const std::string& what);

std::string compress(std::string_view raw, Codec codec);
// `size` is the uncompressed size the page header gives; throws ParquetError naming `what`.
std::string decompress(std::string_view data, fmt::CompressionCodec::type codec, std::size_t size,
                       const std::string& what);

// Thrift's compact protocol over memory.
template <class T>
std::string serialize(const T& value);
// Reads one T from `in` at `pos`, moving `pos` past it; throws ParquetError naming `what`.
template <class T>
T deserialize(std::string_view in, std::size_t& pos, const std::string& what);

}  // namespace avaloha::parquet::detail
