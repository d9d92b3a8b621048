// The `avaloha dxl` subcommands, shared by the two files that hold them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common.hpp"
#include "hal/servo_maintenance.hpp"

namespace avaloha::cli::dxl {

// Prints a library failure in this tool's words (the command that does what it asks for) and
// gives its exit code (2: bad input, 1: the bus or a servo).
int fail(const hal::maintenance::MaintenanceError& e, const BusOptions& o);
// A scan's warning with the command that fixes it.
std::string warning_text(const hal::maintenance::ScanWarning& w);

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
