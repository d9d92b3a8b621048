// Deliberately wrong: a library of host/ naming the simulated backend (see host_includes_dxl.cpp).
#include "sim/robot.hpp"
