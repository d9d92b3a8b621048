// Test helper: a JSON file nested far past any reader's depth, as a hostile or broken file is.
#pragma once

#include <filesystem>
#include <fstream>
#include <string>

namespace avaloha::testing {

// {"KEY": [[[ ... ]]]} with `depth` levels of arrays.
inline void write_deep_json(const std::filesystem::path& path, const std::string& key,
                            int depth = 100000) {
  std::ofstream f(path);
  f << "{\"" << key << "\": " << std::string(static_cast<std::size_t>(depth), '[')
    << std::string(static_cast<std::size_t>(depth), ']') << "}";
}

}  // namespace avaloha::testing
