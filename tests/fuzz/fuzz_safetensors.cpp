// libFuzzer target: a safetensors file (LeRobot's checkpoints; its 8-byte length and JSON header
// come from whoever wrote the file). Parsed or refused by name; every tensor it accepts reads.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <vector>

#include "host/act/safetensors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const auto f = avaloha::act::SafetensorsFile::parse({data, data + size}, "fuzz.safetensors");
    for (const auto& t : f.tensors()) {
      std::size_t n = 1;
      for (const auto d : t.shape)
        n *= static_cast<std::size_t>(d);
      if (f.floats(t).size() != n) std::abort();
    }
  } catch (const std::runtime_error&) {
  }
  return 0;
}
