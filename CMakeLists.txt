# AV-ALOHA C++ stack: one target per top-level folder; target visibility encodes the layering
# (protocol <- hal <- sim; host sees hal interfaces only; firmware-sim never sees host; host/app,
# the composition root, is the only library that names backends).
cmake_minimum_required(VERSION 3.25)
project(avaloha VERSION 0.1.0 LANGUAGES C CXX)  # C: FindHDF5 probes with the C compiler

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(AVALOHA_WERROR "Treat warnings as errors (CI turns this on)" OFF)
option(AVALOHA_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(AVALOHA_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(AVALOHA_BENCH "Build the Google Benchmark programs" ON)
option(AVALOHA_TOOLS "Build the avaloha command and firmware-sim executable" ON)

add_library(avaloha_warnings INTERFACE)
target_compile_options(avaloha_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       -Wnon-virtual-dtor -Wold-style-cast -Wcast-align -Wunused
                       -Woverloaded-virtual -Wimplicit-fallthrough)
if(AVALOHA_WERROR)
  target_compile_options(avaloha_warnings INTERFACE -Werror)
endif()

# RelWithDebInfo (the default): line tables are what backtraces, sanitizer reports and perf
# need; full debug info (variables, for a debugger) costs a third more compile time on every
# build, CI's included.
set(AVALOHA_DEBUG_INFO lines CACHE STRING "Debug info: lines (-g1) or full (-g)")
set_property(CACHE AVALOHA_DEBUG_INFO PROPERTY STRINGS lines full)
if(AVALOHA_DEBUG_INFO STREQUAL "lines")
  add_compile_options($<$<CONFIG:RelWithDebInfo>:-g1>)
elseif(NOT AVALOHA_DEBUG_INFO STREQUAL "full")
  message(FATAL_ERROR "AVALOHA_DEBUG_INFO is '${AVALOHA_DEBUG_INFO}': use lines or full")
endif()

if(AVALOHA_SANITIZE)
  # -O1, as the sanitizers' own documentation advises: Eigen stays fast enough for the IK tests
  # (at -O0 they run 100x slower) and the build takes half the time of -O2's.
  add_compile_options(-O1 -fsanitize=address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)

add_subdirectory(protocol)
add_subdirectory(hal)
option(AVALOHA_SIM "Build the MuJoCo simulation (needs libmujoco-dev)" ON)
option(AVALOHA_ACT "Build the ACT policy and trainer (needs libtorch-dev)" ON)
add_subdirectory(firmware-sim)
if(AVALOHA_SIM)
  add_subdirectory(sim)
endif()
add_subdirectory(host)
add_subdirectory(host/app)
if(AVALOHA_TOOLS)
  add_subdirectory(tools)
endif()

enable_testing()
add_subdirectory(tests)
