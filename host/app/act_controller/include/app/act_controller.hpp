// Registers the "act" controller type (an ACT checkpoint as a host-loop controller) with sessions.
#pragma once

namespace avaloha::app {

// Call once at start in a program that links avaloha::app_act (libtorch).
void register_act_controller();

}  // namespace avaloha::app
