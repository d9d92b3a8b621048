// Who drives the hands and when the head drives the camera in teleoperation: the modes a run
// config names, apart from the controller so that a config reader needs nothing else.
#pragma once

#include <cstdint>

namespace avaloha::host::teleop {

enum class Hands : std::uint8_t {
  kLeaders,      // joint copy from the leader arms (the real robot's way)
  kControllers,  // VR controllers through the cost IK, triggers close the grippers (the paper's
                 // sim)
  kHold,         // the manipulators hold (head only)
};
enum class HeadClutch : std::uint8_t { kAlways, kGrip };  // grip: either controller's grip held

}  // namespace avaloha::host::teleop
