// libFuzzer target: LeRobot's ACT config.json and processor pipeline JSONs. A config that
// validates, or one error naming the file; what it accepts writes back as a config.json it reads
// as the same; a pipeline gives its normaliser's state file (a plain file name) or one error.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <stdexcept>

#include "host/act/lerobot_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto j = nlohmann::json::parse(data, data + size, nullptr, false);
  if (j.is_discarded()) return 0;
  for (const char* step : {"normalizer_processor", "unnormalizer_processor"}) {
    try {
      const auto n = avaloha::act::read_normaliser_step(j, step, "policy_preprocessor.json");
      if (n.state_file.empty() || n.state_file.find('/') != std::string::npos) std::abort();
    } catch (const std::runtime_error&) {
    }
  }
  try {
    auto c = avaloha::act::from_lerobot_config(j, "config.json");
    c.validate();
    const auto back = avaloha::act::from_lerobot_config(avaloha::act::to_lerobot_config(c), "x");
    if (back.cameras != c.cameras || back.chunk_size != c.chunk_size ||
        back.state_dim != c.state_dim || back.dim_model != c.dim_model)
      std::abort();
  } catch (const std::runtime_error&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
