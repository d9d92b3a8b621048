// Text commands that steer firmware-sim at run time (stdin or --fault): faults, hand moves.
#pragma once

#include <string>
#include <vector>

#include "fwsim/chain.hpp"

namespace avaloha::fwsim {

struct Command {
  std::string verb;
  std::string bus;  // empty for global verbs (status, quit)
  std::vector<std::string> args;
};

// Splits a line into a command; throws std::invalid_argument naming the problem.
Command parse_command(const std::string& line);

// What a bus-level command asks of the pty layer besides changing the chain.
struct PortAction {
  bool unplug = false;
  bool replug = false;
  int replug_after_ms = -1;
};

// Applies a bus command to `chain`; throws std::invalid_argument with a usage hint.
PortAction apply_command(const Command& cmd, Chain& chain);

std::string command_help();

// One --bus: NAME=LAYOUT[,factory=ID][,baud=BPS][,rdt=N]; throws std::invalid_argument naming
// the spec and the part that is wrong.
struct BusSpec {
  std::string name;
  const protocol::ArmLayout* layout = nullptr;
  LayoutOptions options;
};
BusSpec parse_bus_spec(const std::string& spec);

}  // namespace avaloha::fwsim
