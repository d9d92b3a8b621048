// A test's own folder in the temporary folder: avaloha_<program>_<name>_<pid>, which
// support/tmp_cleanup.cpp removes when the program's tests pass (a failure keeps it to look at).
#pragma once

#include <errno.h>  // program_invocation_short_name
#include <unistd.h>

#include <filesystem>
#include <string>

namespace avaloha::testing {

// The folder's path, with nothing at it (what a command under test is to create).
inline std::filesystem::path scratch_path(const std::string& name) {
  const auto p = std::filesystem::temp_directory_path() /
                 ("avaloha_" + std::string(program_invocation_short_name) + "_" + name + "_" +
                  std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  return p;
}

// The folder, made fresh and empty.
inline std::filesystem::path scratch(const std::string& name) {
  auto p = scratch_path(name);
  std::filesystem::create_directories(p);
  return p;
}

}  // namespace avaloha::testing
