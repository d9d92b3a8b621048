// The episodes of a dataset folder, in the order training and export take them.
#include <algorithm>
#include <nlohmann/json.hpp>

#include "hal/json_file.hpp"
#include "host/episode_reader.hpp"

namespace avaloha::host {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::vector<fs::path> list_episode_files(const fs::path& dir) {
  std::vector<fs::path> files;
  const auto index = dir / "index.json";
  if (fs::exists(index)) {
    const auto where = index.string();
    const json j = hal::read_json_file(where, "dataset index");
    if (!j.is_object() || (j.contains("attempts") && !j["attempts"].is_array()))
      throw hal::JsonFileError(where +
                               ": must be {\"attempts\": [...]} (as avaloha collect "
                               "writes it; move it away to train on every episode_*.hdf5)");
    std::size_t i = 0;
    for (const auto& a : j.value("attempts", json::array())) {
      const auto at = where + " attempts[" + std::to_string(i++) + "]";
      const auto file = hal::string_field(a, "file", "", at);
      if (!file.empty() && hal::bool_field(a, "success", true, at))  // not marked failed
        files.push_back(dir / file);
    }
  } else {
    for (const auto& e : fs::directory_iterator(dir)) {
      const auto name = e.path().filename().string();
      if (name.rfind("episode_", 0) == 0 && e.path().extension() == ".hdf5")
        files.push_back(e.path());
    }
    // episode_2 before episode_10, as the recorder numbers them.
    std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
      const auto na = a.stem().string().substr(8), nb = b.stem().string().substr(8);
      return na.size() != nb.size() ? na.size() < nb.size() : na < nb;
    });
  }
  return files;
}

}  // namespace avaloha::host
