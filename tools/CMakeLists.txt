# tools/: the `avaloha` command. Each subcommand's file parses flags, calls the libraries (the
# application layer for anything that runs the robot) and prints. Three programs, one command:
#   avaloha        the bus tools, kinematics, `sim info`, `run`, `collect`: no OpenCV codecs or video
#                  (each ~100 ms and 100-200 shared libraries to load) and no libtorch (~500 ms);
#   avaloha-media  the same plus what writes images and video or opens UVC cameras (demo, replay,
#                  sim render / gaze, bench, bringup, run with camera devices);
#   avaloha-learn  all of it plus train, eval and the act controller (libtorch).
# `avaloha` hands a call to the program that has it (exec, same arguments): users type avaloha.
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)

add_library(avaloha_cli OBJECT avaloha/common.cpp avaloha/programs.cpp avaloha/dxl_command.cpp
            avaloha/dxl_servo_command.cpp)
target_link_libraries(avaloha_cli PUBLIC avaloha::hal_dxl avaloha::servo_maintenance
                      avaloha::fwsim_process CLI11::CLI11
                      nlohmann_json::nlohmann_json PRIVATE avaloha_warnings)
add_executable(avaloha avaloha/main.cpp)
set_target_properties(avaloha PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
if(TARGET avaloha_kin)
  target_sources(avaloha_cli PRIVATE avaloha/kin_command.cpp)
  target_link_libraries(avaloha_cli PUBLIC avaloha::kin)
  target_compile_definitions(avaloha_cli PUBLIC AVALOHA_WITH_KIN=1)
endif()
if(NOT TARGET avaloha_app)
  # No simulation in this build (the sanitizer build): the bus tools and kinematics only.
  target_compile_definitions(avaloha PRIVATE AVALOHA_BUS_ONLY=1)
  target_link_libraries(avaloha PRIVATE avaloha_cli avaloha_warnings)
  return()
endif()

target_sources(avaloha_cli PRIVATE avaloha/sim_info_command.cpp avaloha/run_command.cpp avaloha/teleop_command.cpp avaloha/teleop_status.cpp
               avaloha/collect_command.cpp avaloha/recover_command.cpp)
target_link_libraries(avaloha_cli PUBLIC avaloha::app avaloha::sim avaloha::host avaloha::record
                      avaloha::ik_stage)
target_link_libraries(avaloha PRIVATE avaloha_cli avaloha_warnings)

# OpenCV encodes what the simulation renders (PNG, MP4) and draws the plots; sim/ hands out RGB.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio)
add_library(avaloha_cli_media OBJECT avaloha/demo_command.cpp avaloha/sim_demo.cpp
            avaloha/sim_render_command.cpp avaloha/gaze_command.cpp avaloha/replay_command.cpp
            avaloha/bench_command.cpp avaloha/bringup_command.cpp avaloha/sweep_command.cpp
            avaloha/teleop_browser.cpp avaloha/dataset_command.cpp)

target_link_libraries(avaloha_cli_media PUBLIC avaloha_cli avaloha::app_lerobot avaloha::app_uvc avaloha::app_bringup avaloha::app_media avaloha::app_bench avaloha::app_sweep avaloha::app_browser opencv_core
                      opencv_imgproc opencv_imgcodecs opencv_videoio PRIVATE avaloha_warnings)
target_include_directories(avaloha_cli_media SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(avaloha_cli_media PRIVATE AVALOHA_WITH_SIM_DEMO=1)
add_executable(avaloha-media avaloha/main.cpp)
target_link_libraries(avaloha-media PRIVATE avaloha_cli avaloha_cli_media avaloha_warnings)
target_compile_definitions(avaloha-media PRIVATE AVALOHA_WITH_MEDIA=1)
set_target_properties(avaloha-media PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
add_dependencies(avaloha avaloha-media)  # `avaloha demo` needs it beside it

if(TARGET avaloha_act)
  # ACT: train on our episodes, evaluate in the simulation, the act controller (libtorch here only).
  add_executable(avaloha-learn avaloha/main.cpp avaloha/train_command.cpp avaloha/train_lerobot.cpp
                 avaloha/eval_command.cpp
                 avaloha/act_command.cpp)
  target_link_libraries(avaloha-learn PRIVATE avaloha_cli avaloha_cli_media avaloha::app_act avaloha::app_eval
                        avaloha::app_lerobot_train
                        avaloha::act avaloha_warnings)
  target_compile_definitions(avaloha-learn PRIVATE AVALOHA_WITH_MEDIA=1 AVALOHA_WITH_ACT=1)
  set_target_properties(avaloha-learn PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
  add_dependencies(avaloha avaloha-learn)  # `avaloha train` needs it beside it
endif()
