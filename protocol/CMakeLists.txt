# protocol/: Dynamixel Protocol 2.0 codec and control tables. Pure: no I/O, no allocation after
# set-up, depends on nothing of ours.
add_library(avaloha_protocol STATIC
  src/crc.cpp
  src/encode.cpp
  src/parser.cpp
  src/fast_reply.cpp
  src/control_table.cpp
  src/units.cpp
  src/arm_layout.cpp
  src/robot_description.cpp)
add_library(avaloha::protocol ALIAS avaloha_protocol)
target_include_directories(avaloha_protocol PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_protocol PRIVATE avaloha_warnings)
set_target_properties(avaloha_protocol PROPERTIES POSITION_INDEPENDENT_CODE ON)

# The LCM message types of the telemetry (protocol/lcm/*.lcm, fixed-size arrays), generated into
# header-only C++ by lcm-gen at build time. Debian's liblcm-dev ships no CMake config.
find_path(LCM_INCLUDE_DIR lcm/lcm-cpp.hpp REQUIRED)
find_library(LCM_LIBRARY lcm REQUIRED)
find_program(LCM_GEN lcm-gen REQUIRED)
if(NOT TARGET lcm::lcm)
  add_library(lcm::lcm UNKNOWN IMPORTED GLOBAL)
  set_target_properties(lcm::lcm PROPERTIES IMPORTED_LOCATION ${LCM_LIBRARY}
                        INTERFACE_INCLUDE_DIRECTORIES ${LCM_INCLUDE_DIR})
endif()
file(GLOB lcm_types CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/lcm/*.lcm)
set(lcm_out ${CMAKE_CURRENT_BINARY_DIR}/lcmtypes)
set(lcm_headers "")
foreach(t ${lcm_types})
  get_filename_component(n ${t} NAME_WE)
  list(APPEND lcm_headers ${lcm_out}/avaloha_lcm/${n}.hpp)
endforeach()
add_custom_command(OUTPUT ${lcm_headers}
                   COMMAND ${LCM_GEN} -x --cpp-std c++11 --cpp-hpath ${lcm_out} ${lcm_types}
                   DEPENDS ${lcm_types} COMMENT "LCM types from protocol/lcm")
add_custom_target(avaloha_lcmtypes_gen DEPENDS ${lcm_headers})
add_library(avaloha_lcmtypes INTERFACE)
add_library(avaloha::lcmtypes ALIAS avaloha_lcmtypes)
add_dependencies(avaloha_lcmtypes avaloha_lcmtypes_gen)
# SYSTEM: generated code is not held to our warning flags.
target_include_directories(avaloha_lcmtypes SYSTEM INTERFACE ${lcm_out})
target_link_libraries(avaloha_lcmtypes INTERFACE lcm::lcm)
