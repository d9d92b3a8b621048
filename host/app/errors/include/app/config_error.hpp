// A request that cannot run (a config, an option, a state file): names the file or key and what
// to do; front ends exit 2 on it. Header only, for the application layer's libraries that share it
// without depending on each other (sessions, bring-up).
#pragma once

#include <stdexcept>

namespace avaloha::app {

struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace avaloha::app
