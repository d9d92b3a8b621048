// The live LeRobot recorder's intent log undone or finished (lerobot_recovery.hpp).
#include "app/lerobot_recovery.hpp"

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "hal/json_file.hpp"

namespace avaloha::app {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::vector<std::string> recover_lerobot_dataset(const std::string& dir_text) {
  std::vector<std::string> done;
  const fs::path dir(dir_text);
  const fs::path pending = dir / kLeRobotPending;
  std::error_code ec;
  if (fs::exists(pending / "episode.json")) {
    json j;
    try {
      j = hal::read_json_file((pending / "episode.json").string(), "intent log");
    } catch (const std::exception&) {
      j = json::object();  // torn while written: the commit had not begun
    }
    const std::int64_t episode = j.value("episode", std::int64_t{-1});
    std::int64_t committed = 0;
    if (fs::exists(dir / "meta" / "info.json")) try {
        committed = hal::read_json_file((dir / "meta" / "info.json").string(), "info")
                        .value("total_episodes", std::int64_t{0});
      } catch (const std::exception&) {
      }
    if (episode >= 0 && committed > episode) {
      done.push_back("episode " + std::to_string(episode) + " was committed; kept");
    } else if (episode >= 0) {
      for (const auto& f : j.value("files", json::array()))
        fs::remove(dir / f.get<std::string>(), ec);
      for (const char* name : {"tasks.parquet", "stats.json"}) {
        if (fs::exists(pending / name))
          fs::rename(pending / name, dir / "meta" / name, ec);
        else if (j.value(std::string("had_") + name, true) == false)
          fs::remove(dir / "meta" / name, ec);
      }
      done.push_back("episode " + std::to_string(episode) +
                     " was cut off while being saved; taken out");
    }
  }
  fs::remove_all(pending, ec);
  if (fs::is_directory(dir))
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
      const auto ext = e.path().extension();
      if (e.is_regular_file() && (ext == ".partial" || ext == ".tmp")) {
        done.push_back("removed " + e.path().lexically_relative(dir).string());
        fs::remove(e.path(), ec);
      }
    }
  return done;
}

}  // namespace avaloha::app
