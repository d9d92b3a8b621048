// libFuzzer target: the Parquet reader on any bytes (the corpus: files the writer wrote, with every
// codec, the dictionary and list columns). It reads them or refuses them with a ParquetError
// naming what is wrong; it never crashes, hangs or reads past a buffer.
#include <cstddef>
#include <cstdint>
#include <string>

#include "parquet/parquet.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const auto t = avaloha::parquet::read_bytes(
        std::string(reinterpret_cast<const char*>(data), size), "input");
    (void)t;
  } catch (const avaloha::parquet::ParquetError&) {
  }
  return 0;
}
