// Deliberately wrong: a library of host/ naming the Dynamixel backend. Never part of the build;
// the layering test builds it with host's usage requirements and passes when the header is not
// found (CMake target visibility keeps the backends out of host/'s include path).
#include "hal/dxl_arm.hpp"
