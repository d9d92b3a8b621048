# host/app: the application layer, the composition root; one folder a target, each with its own
# include/app and src/, so a target sees only the headers of what it links:
#   session/         avaloha::session  RunConfig (one strict JSON reader), the backends (the only
#                    code besides tests that names sim::SimRobot, hal::DxlArm and firmware-sim),
#                    the controller registry, sessions; the pieces they assemble (the scripted
#                    demonstrator, teleop's inputs). It knows no front end.
#   frontends/       avaloha::app      what runs sessions: scripted episodes and datasets, teleop's
#                    traces and the headset's config, replay, the 2-arm re-render, gaze, stage tables
#   fwsim_process/   firmware-sim as a child process      uvc/     UVC cameras as a camera backend
#   media/           videos, contact sheets, sim render   browser/ the headset page's server
#   browser_messages/ the page's messages (fuzzed alone)  bench/   the per-stage bench
#   sweep/           the paper's sweeps                   act_controller/, eval/: ACT in sessions
#   bringup/         the guided bring-up, a file a step   errors/  ConfigError (header only)
#   lerobot/         LeRobot v3.0 datasets: the export, the reader, MP4 on FFmpeg's libraries
#   lerobot_train/   a LeRobot dataset as ACT's training set (libtorch builds only)
# Every program (`avaloha`, tests, benchmarks) links these and only parses and prints.
find_package(nlohmann_json REQUIRED)

# ConfigError, shared by the libraries below without their depending on each other.
add_library(avaloha_app_errors INTERFACE)
add_library(avaloha::app_errors ALIAS avaloha_app_errors)
target_include_directories(avaloha_app_errors INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/errors/include)

# Starting firmware-sim as a child process (the hil backend, the bus demo, tests, benchmarks).
add_library(avaloha_fwsim_process STATIC fwsim_process/src/fwsim_process.cpp)
add_library(avaloha::fwsim_process ALIAS avaloha_fwsim_process)
target_include_directories(avaloha_fwsim_process PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/fwsim_process/include)
target_link_libraries(avaloha_fwsim_process PUBLIC avaloha::hal_dxl
                      PRIVATE nlohmann_json::nlohmann_json avaloha_warnings)

# The headset page's messages (JSON, schema-checked): no backend, no network; fuzzed on its own.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
add_library(avaloha_browser_messages STATIC browser_messages/src/messages.cpp)
add_library(avaloha::browser_messages ALIAS avaloha_browser_messages)
target_include_directories(avaloha_browser_messages PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/browser_messages/include)
# The messages carry teleop's message type (host/teleop.hpp, header only: no teleop library, so
# that the fuzz build, which has no kinematic chains, fuzzes them too).
target_include_directories(avaloha_browser_messages PUBLIC ${PROJECT_SOURCE_DIR}/host/teleop/include
                           ${PROJECT_SOURCE_DIR}/host/kin/include)
target_link_libraries(avaloha_browser_messages PUBLIC avaloha::host Eigen3::Eigen
                      PRIVATE nlohmann_json::nlohmann_json avaloha_warnings)

if(NOT (TARGET avaloha_sim AND TARGET avaloha_kin))
  message(STATUS "host/app skipped: it needs sim/ and host/kin")
  return()
endif()
add_library(avaloha_session STATIC session/src/run_config.cpp session/src/backend.cpp
            session/src/controller_registry.cpp session/src/session.cpp session/src/session_parts.cpp
            session/src/session_report.cpp session/src/scripted_demo.cpp
            session/src/teleop_inputs.cpp session/src/dagger.cpp)
add_library(avaloha::session ALIAS avaloha_session)
target_include_directories(avaloha_session PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/session/include)
target_link_libraries(avaloha_session
                      PUBLIC avaloha::host avaloha::record avaloha::sim avaloha::fwsim_process
                             avaloha::teleop avaloha::app_errors
                             nlohmann_json::nlohmann_json avaloha::json_file
                      PRIVATE avaloha::hal_dxl avaloha::telemetry
                              avaloha::ik_stage avaloha::kin avaloha_warnings)

add_library(avaloha_app STATIC frontends/src/scripted_episode.cpp frontends/src/teleop_sessions.cpp
            frontends/src/replay.cpp frontends/src/dataset.cpp frontends/src/rerender.cpp
            frontends/src/stage_table.cpp frontends/src/gaze.cpp frontends/src/folder_lock.cpp
            frontends/src/find_program.cpp frontends/src/lerobot_recovery.cpp)
add_library(avaloha::app ALIAS avaloha_app)
target_include_directories(avaloha_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/frontends/include)
target_link_libraries(avaloha_app PUBLIC avaloha::session
                      PRIVATE avaloha::kin avaloha::parquet avaloha_warnings)

# The UVC cameras (OpenCV videoio: ~150 ms of start-up) as the camera backend of sessions; only the
# programs that call register_uvc_cameras() link it.
add_library(avaloha_app_uvc STATIC uvc/src/uvc_cameras.cpp)
add_library(avaloha::app_uvc ALIAS avaloha_app_uvc)
target_include_directories(avaloha_app_uvc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/uvc/include)
target_link_libraries(avaloha_app_uvc PUBLIC avaloha::app PRIVATE avaloha::hal_uvc avaloha_warnings)

# LeRobot v3.0 datasets (docs/DATASETS.md): the export from our episodes, the metadata reader,
# and MP4 through FFmpeg's own libraries (exact presentation times, SVT-AV1 / x264; OpenCV's
# writer sets neither the time base nor the GOP).
find_package(PkgConfig REQUIRED)
pkg_check_modules(AVALOHA_LIBAV REQUIRED IMPORTED_TARGET libavformat libavcodec libavutil libswscale)
add_library(avaloha_app_lerobot STATIC lerobot/src/lerobot_export.cpp lerobot/src/lerobot_dataset.cpp
            lerobot/src/lerobot_format.cpp lerobot/src/lerobot_recorder.cpp
            lerobot/src/mp4_video.cpp)
add_library(avaloha::app_lerobot ALIAS avaloha_app_lerobot)
target_include_directories(avaloha_app_lerobot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/lerobot/include)
target_link_libraries(avaloha_app_lerobot PUBLIC avaloha::app_errors nlohmann_json::nlohmann_json
                      PRIVATE avaloha::app avaloha::record avaloha::parquet avaloha::json_file
                      PkgConfig::AVALOHA_LIBAV avaloha_warnings)

# Episodes as pictures (MP4 of every camera, contact sheets) with OpenCV's encoders.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio)
add_library(avaloha_app_media STATIC media/src/episode_media.cpp media/src/sim_render.cpp)
add_library(avaloha::app_media ALIAS avaloha_app_media)
target_include_directories(avaloha_app_media PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/media/include)
target_include_directories(avaloha_app_media SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(avaloha_app_media PUBLIC avaloha::record avaloha::app opencv_core
                      opencv_videoio PRIVATE opencv_imgproc opencv_imgcodecs avaloha_warnings)

# The headset in the browser (docs/TELEOP.md): the page's server (Boost.Beast + OpenSSL), the eyes
# over WebRTC (GStreamer's webrtcbin), the certificate and QR code, and the page itself
# (host/app/browser/web, built into the binary: nothing is fetched at run time).
find_package(Boost 1.81 CONFIG REQUIRED COMPONENTS headers)
find_package(OpenSSL REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(GST REQUIRED IMPORTED_TARGET gstreamer-1.0 gstreamer-app-1.0
                  gstreamer-webrtc-1.0 gstreamer-sdp-1.0 nice)
pkg_check_modules(QRENCODE REQUIRED IMPORTED_TARGET libqrencode)
file(GLOB web_files CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/browser/web
     ${CMAKE_CURRENT_SOURCE_DIR}/browser/web/*.html ${CMAKE_CURRENT_SOURCE_DIR}/browser/web/*.js
     ${CMAKE_CURRENT_SOURCE_DIR}/browser/web/*.css)
set(web_assets ${CMAKE_CURRENT_BINARY_DIR}/generated/web_assets.cpp)
list(TRANSFORM web_files PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/browser/web/ OUTPUT_VARIABLE web_paths)
string(REPLACE ";" "," web_list "${web_files}")
add_custom_command(
  OUTPUT ${web_assets}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/generated
  COMMAND ${CMAKE_COMMAND} -DFILES=${web_list} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/browser/web
          -DOUT=${web_assets} -P ${CMAKE_CURRENT_SOURCE_DIR}/browser/web/embed.cmake
  DEPENDS ${web_paths} ${CMAKE_CURRENT_SOURCE_DIR}/browser/web/embed.cmake
  COMMENT "The headset page into the binary")
add_library(avaloha_app_browser STATIC browser/src/server.cpp browser/src/certificate.cpp
            browser/src/webrtc.cpp browser/src/headset.cpp ${web_assets})
add_library(avaloha::app_browser ALIAS avaloha_app_browser)
target_include_directories(avaloha_app_browser PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/browser/include)
target_link_libraries(avaloha_app_browser PUBLIC avaloha::app avaloha::browser_messages
                      PRIVATE Boost::headers OpenSSL::SSL OpenSSL::Crypto PkgConfig::GST
                              avaloha::lcmtypes avaloha::telemetry
                              PkgConfig::QRENCODE opencv_core opencv_imgproc opencv_imgcodecs
                              avaloha_warnings)
target_include_directories(avaloha_app_browser SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# The bench's per-stage timing of a session (app/stage_bench.hpp), with its histogram plot.
add_library(avaloha_app_bench STATIC bench/src/stage_bench.cpp)
add_library(avaloha::app_bench ALIAS avaloha_app_bench)
target_include_directories(avaloha_app_bench PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/bench/include)
target_link_libraries(avaloha_app_bench PUBLIC avaloha::app
                      PRIVATE avaloha::hal_dxl opencv_core opencv_imgproc opencv_imgcodecs
                              avaloha_warnings)
target_include_directories(avaloha_app_bench SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# Sweeps of the paper's experiment (units are avaloha command lines; local or Slurm executors)
# and their report with its plots.
add_library(avaloha_app_sweep STATIC sweep/src/sweep.cpp sweep/src/sweep_report.cpp)
add_library(avaloha::app_sweep ALIAS avaloha_app_sweep)
target_include_directories(avaloha_app_sweep PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/sweep/include)
target_link_libraries(avaloha_app_sweep PUBLIC avaloha::app
                      PRIVATE avaloha::act_core opencv_core opencv_imgproc opencv_imgcodecs avaloha_warnings)
target_include_directories(avaloha_app_sweep SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# The act controller (ACT in libtorch) as a controller type of sessions; only the programs that
# call register_act_controller() link libtorch. Evaluation (rollouts, worker processes, the stage
# table) builds on it.
if(TARGET avaloha_act)
  add_library(avaloha_app_act STATIC act_controller/src/act_controller.cpp)
  add_library(avaloha::app_act ALIAS avaloha_app_act)
  target_include_directories(avaloha_app_act PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/act_controller/include)
  target_link_libraries(avaloha_app_act PUBLIC avaloha::session PRIVATE avaloha::act avaloha_warnings)
  # A LeRobot v3.0 dataset as ACT's training set (avaloha train --dataset).
  add_library(avaloha_app_lerobot_train STATIC lerobot_train/src/lerobot_training_set.cpp
              lerobot_train/src/lerobot_trainer.cpp)
  add_library(avaloha::app_lerobot_train ALIAS avaloha_app_lerobot_train)
  target_include_directories(avaloha_app_lerobot_train PUBLIC
                             ${CMAKE_CURRENT_SOURCE_DIR}/lerobot_train/include)
  target_link_libraries(avaloha_app_lerobot_train PUBLIC avaloha::act avaloha::app_lerobot
                        PRIVATE avaloha::app avaloha_warnings)
  add_library(avaloha_app_eval STATIC eval/src/eval.cpp)
  add_library(avaloha::app_eval ALIAS avaloha_app_eval)
  target_include_directories(avaloha_app_eval PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/eval/include)
  target_link_libraries(avaloha_app_eval PUBLIC avaloha::app avaloha::act
                        PRIVATE avaloha::app_media opencv_imgproc opencv_imgcodecs
                                avaloha_warnings)
endif()

# Bring-up of an arm on its bus (hal_dxl), with its plots and the ZED check (OpenCV): a library
# behind an operator interface, for `avaloha bringup` and later a page.
add_library(avaloha_app_bringup STATIC bringup/src/bringup.cpp bringup/src/discover.cpp
            bringup/src/configure.cpp bringup/src/zero_directions.cpp bringup/src/sweep.cpp
            bringup/src/camera_write.cpp)
add_library(avaloha::app_bringup ALIAS avaloha_app_bringup)
target_include_directories(avaloha_app_bringup PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/bringup/include)
target_include_directories(avaloha_app_bringup SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(avaloha_app_bringup PUBLIC nlohmann_json::nlohmann_json avaloha::app_errors
                      PRIVATE avaloha::hal_dxl avaloha::servo_maintenance avaloha::host
                              avaloha::protocol opencv_core opencv_imgproc
                              opencv_imgcodecs opencv_videoio avaloha_warnings)
