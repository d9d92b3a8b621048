# sim/: the MuJoCo 2.2 model of AV-ALOHA (text MJCF in models/), the five tasks, the world API and
# the offscreen renderer, and the simulated HAL backend (SimRobot). Depends on hal/ and MuJoCo (and
# GL, loaded at run time); nothing below it includes it.
find_package(mujoco REQUIRED)
if(NOT EXISTS /usr/include/libqhull_r)
  # Debian 2.2.2-3 lists the qhull include dir in the target; without libqhull-dev it is missing.
  set_target_properties(mujoco::mujoco PROPERTIES INTERFACE_INCLUDE_DIRECTORIES /usr/include)
endif()

add_library(avaloha_sim STATIC src/task.cpp src/world.cpp src/renderer.cpp src/robot.cpp
            src/scripted.cpp)
add_library(avaloha::sim ALIAS avaloha_sim)
target_include_directories(avaloha_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_sim PUBLIC mujoco::mujoco avaloha::hal_api avaloha::protocol PRIVATE ${CMAKE_DL_LIBS} avaloha::json_file avaloha_warnings)
target_compile_definitions(avaloha_sim PRIVATE
                           AVALOHA_SOURCE_MODEL_DIR="${CMAKE_CURRENT_SOURCE_DIR}/models")

# Writes the arms' kinematic chains, read off this model, as C++ data for host/kin (built and run
# by the build whenever a model file changes).
add_executable(avaloha-kin-gen tools/kin_gen.cpp)
target_link_libraries(avaloha-kin-gen PRIVATE avaloha::sim avaloha_warnings)
