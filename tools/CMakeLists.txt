# tools/: the `avaloha` command and the helpers it shares with tests and benchmarks.
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)

add_library(avaloha_tools_support STATIC support/src/fwsim_process.cpp)
target_include_directories(avaloha_tools_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support/include)
target_link_libraries(avaloha_tools_support PUBLIC avaloha::hal PRIVATE nlohmann_json::nlohmann_json
                      avaloha_warnings)

add_executable(avaloha avaloha/main.cpp avaloha/common.cpp avaloha/dxl_command.cpp
               avaloha/demo_command.cpp)
target_link_libraries(avaloha PRIVATE avaloha::hal avaloha_tools_support CLI11::CLI11
                      nlohmann_json::nlohmann_json avaloha_warnings)
if(TARGET avaloha_sim)
  # OpenCV encodes what the simulation renders (PNG, MP4); sim/ itself hands out raw RGB.
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio)
  target_sources(avaloha PRIVATE avaloha/sim_command.cpp avaloha/run_command.cpp
                 avaloha/replay_command.cpp avaloha/export.cpp
                 avaloha/bringup_command.cpp avaloha/bench_command.cpp)
  target_link_libraries(avaloha PRIVATE avaloha::sim avaloha::host avaloha::record avaloha::telemetry avaloha::hal_uvc
                        avaloha::ik_stage
                        ${OpenCV_LIBS})
  target_compile_definitions(avaloha PRIVATE AVALOHA_WITH_SIM=1)
endif()
if(TARGET avaloha_kin)
  target_sources(avaloha PRIVATE avaloha/kin_command.cpp)
  target_link_libraries(avaloha PRIVATE avaloha::kin)
  target_compile_definitions(avaloha PRIVATE AVALOHA_WITH_KIN=1)
  if(TARGET avaloha_sim)
    target_sources(avaloha PRIVATE avaloha/gaze_command.cpp avaloha/collect_command.cpp
                   avaloha/scripted_episode.cpp avaloha/sim_demo.cpp avaloha/rerender.cpp)
    target_compile_definitions(avaloha PRIVATE AVALOHA_WITH_SIM_DEMO=1)
  endif()
endif()
if(TARGET avaloha_act AND TARGET avaloha_sim)
  # ACT: train on our episodes, evaluate in the simulation (libtorch links here only).
  target_sources(avaloha PRIVATE avaloha/train_command.cpp avaloha/eval_command.cpp)
  target_link_libraries(avaloha PRIVATE avaloha::act)
  target_compile_definitions(avaloha PRIVATE AVALOHA_WITH_ACT=1)
endif()
set_target_properties(avaloha PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
