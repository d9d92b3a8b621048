// libFuzzer target: calibration files. A calibration or one std::runtime_error naming the file,
// never a crash, another exception or a calibration that breaks its own joint map.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include "hal/dxl_arm.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const auto c = avaloha::hal::calibration_from_text(text, "fuzz.json");
    const avaloha::hal::JointMap map(c);  // what it was accepted for
    const auto again = avaloha::hal::calibration_from_text(avaloha::hal::calibration_json(c), "x");
    if (again.layout != c.layout || again.joints.size() != c.joints.size()) std::abort();
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).rfind("fuzz.json", 0) != 0) std::abort();  // names the file
  }
  return 0;
}
