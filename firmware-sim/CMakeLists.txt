# firmware-sim/: a separate process that answers as Dynamixel servo chains on pseudo-terminals.
# The core (servo model, chain, commands) is a library so tests can also drive it in-process.
# It never includes host/.
add_library(avaloha_fwsim_core STATIC src/servo.cpp src/chain.cpp src/commands.cpp)
add_library(avaloha::fwsim ALIAS avaloha_fwsim_core)
target_include_directories(avaloha_fwsim_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_fwsim_core PUBLIC avaloha::protocol PRIVATE avaloha_warnings)

if(AVALOHA_TOOLS)
  find_package(CLI11 REQUIRED)
  find_package(nlohmann_json REQUIRED)
  add_executable(avaloha-firmware-sim src/main.cpp)
  target_link_libraries(avaloha-firmware-sim PRIVATE avaloha::fwsim avaloha::hal_dxl avaloha::json_file CLI11::CLI11
                        nlohmann_json::nlohmann_json Threads::Threads avaloha_warnings)
  if(AVALOHA_SIM)
    # --physics: the servos' shafts moved by the MuJoCo world (lockstep HIL).
    add_library(avaloha_fwsim_physics STATIC src/physics.cpp)
    target_include_directories(avaloha_fwsim_physics PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
    target_link_libraries(avaloha_fwsim_physics PUBLIC avaloha::fwsim avaloha::hal_dxl
                          PRIVATE avaloha::sim avaloha_warnings)
    target_link_libraries(avaloha-firmware-sim PRIVATE avaloha_fwsim_physics)
    target_compile_definitions(avaloha-firmware-sim PRIVATE AVALOHA_FWSIM_PHYSICS)
  endif()
  set_target_properties(avaloha-firmware-sim PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()
