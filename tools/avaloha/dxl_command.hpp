// The `avaloha dxl` subcommands, shared by the two files that hold them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common.hpp"
#include "hal/dxl_tool.hpp"

namespace avaloha::cli::dxl {

// Prints a library failure and gives its exit code (1: the bus or a servo, 2: bad input).
int fail(const hal::tool::ToolError& e);

int cmd_ping(BusOptions& o, std::uint8_t id);
int cmd_read(BusOptions& o, std::uint8_t id, const std::vector<std::string>& names);
int cmd_write(BusOptions& o, std::uint8_t id, const std::string& name, const std::string& value,
              bool si, bool override_safety);
int cmd_dump(BusOptions& o, std::uint8_t id);
int cmd_set_id(BusOptions& o, std::uint8_t id, int new_id);
int cmd_set_baud(BusOptions& o, std::uint8_t id, std::uint32_t new_baud);
int cmd_set_rdt(BusOptions& o, std::uint8_t id, int us);
int cmd_reboot(BusOptions& o, std::uint8_t id);

}  // namespace avaloha::cli::dxl
