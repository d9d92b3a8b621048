// The control for the layering probes: what host/ may include compiles with the same settings.
#include "hal/robot.hpp"
#include "host/loop.hpp"
