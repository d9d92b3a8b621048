# protocol/: Dynamixel Protocol 2.0 codec and control tables. Pure: no I/O, no allocation after
# set-up, depends on nothing of ours.
add_library(avaloha_protocol STATIC
  src/crc.cpp
  src/encode.cpp
  src/parser.cpp
  src/fast_reply.cpp
  src/control_table.cpp
  src/units.cpp
  src/arm_layout.cpp)
add_library(avaloha::protocol ALIAS avaloha_protocol)
target_include_directories(avaloha_protocol PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_protocol PRIVATE avaloha_warnings)
set_target_properties(avaloha_protocol PROPERTIES POSITION_INDEPENDENT_CODE ON)
