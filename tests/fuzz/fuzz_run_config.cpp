// libFuzzer target: the run config reader. Whatever a file holds, the answer is a RunConfig or
// one ConfigError naming the key; never another exception (a library's message) or a crash; a
// config it accepts prints back as a config it accepts again, the same.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>

#include "app/run_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto j = nlohmann::json::parse(data, data + size, nullptr, false);
  if (j.is_discarded()) return 0;  // not JSON: the file reader's error, tested apart
  using avaloha::app::ConfigError;
  using avaloha::app::RunConfig;
  try {
    const RunConfig c = RunConfig::from_json(j, "fuzz.json");
    const auto printed = c.to_json();
    if (RunConfig::from_json(printed, "printed").to_json() != printed) std::abort();
  } catch (const ConfigError&) {
  }
  return 0;
}
