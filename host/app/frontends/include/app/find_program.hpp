// Where a program a command line names is: on PATH, or the path itself when it has a slash.
#pragma once

#include <string>

namespace avaloha::app {

// The executable `name` runs; empty when there is none.
std::string find_program(const std::string& name);

}  // namespace avaloha::app
