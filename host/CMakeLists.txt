# host/: one folder a target, each with its own include/ (so a target sees only the headers of
# the targets it links) and src/:
#   loop/       avaloha::host       the deterministic loop: hal/ interfaces only, never a backend
#   record/     avaloha::record     episodes: the recorder (a TickSink on its own thread), reader
#   telemetry/  avaloha::telemetry  LCM telemetry (a TickSink)
#   act_core/   avaloha::act_core   ACT's torch-free parts (safetensors, config.json, chunking)
#   act/        avaloha::act        ACT in libtorch (model, checkpoints, trainer)
#   kin/        avaloha::kin        the arms' kinematics and IK (Eigen only; sees no MuJoCo)
#   ik_stage/   avaloha::ik_stage   the loop's IK stage on the chains
#   teleop/     avaloha::teleop     teleoperation: the input's conventions, gate and controller
#   parquet/    avaloha::parquet    a Parquet reader and writer (LeRobot's subset; Thrift metadata)
#   app/        the application layer (host/app/CMakeLists.txt)
add_library(avaloha_host STATIC loop/src/loop.cpp loop/src/bus_workers.cpp loop/src/controllers.cpp loop/src/timing.cpp
            loop/src/realtime.cpp)
add_library(avaloha::host ALIAS avaloha_host)
target_include_directories(avaloha_host PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/loop/include)
target_link_libraries(avaloha_host PUBLIC avaloha::hal_api Threads::Threads PRIVATE avaloha_warnings)

# The episode recorder: a TickSink that writes HDF5 on its own thread; and the reader.
find_package(HDF5 REQUIRED COMPONENTS C)
execute_process(COMMAND git describe --always --dirty --tags WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                OUTPUT_VARIABLE avaloha_git OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT avaloha_git)
  set(avaloha_git "unknown")
endif()
add_library(avaloha_record STATIC record/src/episode_recorder.cpp record/src/episode_reader.cpp
                               record/src/episode_recover.cpp record/src/episode_files.cpp)
add_library(avaloha::record ALIAS avaloha_record)
target_include_directories(avaloha_record PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/record/include)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)  # SHA-256 of each dataset
target_link_libraries(avaloha_record PUBLIC avaloha::host Threads::Threads
                      PRIVATE HDF5::HDF5 OpenSSL::Crypto avaloha::json_file nlohmann_json::nlohmann_json
                      avaloha_warnings)
target_compile_definitions(avaloha_record PRIVATE
                           AVALOHA_CODE_VERSION="${PROJECT_VERSION}+${avaloha_git}")

# Parquet (LeRobot v3.0 datasets' tables): Debian 12 has no Arrow, so the subset LeRobot uses is
# read and written here, its metadata in Thrift's compact protocol from a subset of the format's
# IDL (parquet/parquet.thrift, generated at build time), pages in zstd or snappy. No robot, no torch.
find_package(PkgConfig REQUIRED)
pkg_check_modules(THRIFT REQUIRED IMPORTED_TARGET thrift)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(SNAPPY REQUIRED IMPORTED_TARGET snappy)
find_program(THRIFT_COMPILER thrift REQUIRED)
set(parquet_gen ${CMAKE_CURRENT_BINARY_DIR}/generated/parquet)
add_custom_command(
  OUTPUT ${parquet_gen}/parquet_types.cpp ${parquet_gen}/parquet_types.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${parquet_gen}
  COMMAND ${THRIFT_COMPILER} --gen cpp:no_skeleton -out ${parquet_gen}
          ${CMAKE_CURRENT_SOURCE_DIR}/parquet/parquet.thrift
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/parquet/parquet.thrift
  COMMENT "Parquet's metadata types from parquet.thrift")
add_library(avaloha_parquet_format STATIC ${parquet_gen}/parquet_types.cpp)
target_include_directories(avaloha_parquet_format SYSTEM PUBLIC ${parquet_gen})
target_link_libraries(avaloha_parquet_format PUBLIC PkgConfig::THRIFT)
set_target_properties(avaloha_parquet_format PROPERTIES POSITION_INDEPENDENT_CODE ON)
add_library(avaloha_parquet STATIC parquet/src/bytes.cpp parquet/src/writer.cpp parquet/src/reader.cpp)
add_library(avaloha::parquet ALIAS avaloha_parquet)
target_include_directories(avaloha_parquet PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/parquet/include)
target_link_libraries(avaloha_parquet PRIVATE avaloha_parquet_format PkgConfig::ZSTD PkgConfig::SNAPPY
                      avaloha_warnings)

# LCM telemetry: a TickSink that publishes protocol/lcm's messages on its own thread.
add_library(avaloha_telemetry STATIC telemetry/src/lcm_telemetry.cpp)
add_library(avaloha::telemetry ALIAS avaloha_telemetry)
target_include_directories(avaloha_telemetry PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/telemetry/include)
target_link_libraries(avaloha_telemetry PUBLIC avaloha::host Threads::Threads
                      PRIVATE avaloha::lcmtypes avaloha_warnings)

# ACT's torch-free parts: safetensors (LeRobot's checkpoint format), config.json and chunk execution (queue,
# temporal ensembling), so the sanitizer build checks them too.
find_package(nlohmann_json REQUIRED)
add_library(avaloha_act_core STATIC act_core/src/safetensors.cpp act_core/src/chunking.cpp
            act_core/src/lerobot_config.cpp)
add_library(avaloha::act_core ALIAS avaloha_act_core)
target_include_directories(avaloha_act_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/act_core/include)
target_link_libraries(avaloha_act_core PUBLIC avaloha::hal_api nlohmann_json::nlohmann_json
                      avaloha::protocol
                      PRIVATE avaloha::json_file avaloha_warnings)

# ACT in libtorch: the model, its checkpoints, the trainer. Torch stays inside these few
# translation units (each costs ~20 s and 1.4 GB to compile).
if(AVALOHA_ACT)
  find_package(Torch REQUIRED)
  add_library(avaloha_act STATIC act/src/modules.cpp act/src/inference_plan.cpp act/src/policy.cpp
              act/src/train.cpp act/src/dataset.cpp act/src/inspect.cpp
              act/src/policy_controller.cpp act/src/presets.cpp)
  add_library(avaloha::act ALIAS avaloha_act)
  target_include_directories(avaloha_act PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/act/include
                             PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/act/src)
  target_link_libraries(avaloha_act PUBLIC avaloha::host avaloha::act_core
                        PRIVATE avaloha::record avaloha::json_file ${TORCH_LIBRARIES}
                        avaloha_warnings)
endif()

# The chains come from the simulation's model, generated at build time by sim/'s avaloha-kin-gen;
# a build without sim/ (the sanitizer build) takes the file another build generated.
set(AVALOHA_KIN_CHAINS "" CACHE FILEPATH "kin_chains.cpp generated by another build (no sim/ here)")
if(TARGET avaloha-kin-gen)
  set(kin_chains ${CMAKE_CURRENT_BINARY_DIR}/generated/kin_chains.cpp)
  file(GLOB model_files CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/sim/models/*.xml)
  add_custom_command(
    OUTPUT ${kin_chains}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/generated
    COMMAND avaloha-kin-gen --out ${kin_chains} --model-dir ${PROJECT_SOURCE_DIR}/sim/models
    DEPENDS avaloha-kin-gen ${model_files}
    COMMENT "Kinematic chains from sim/models")
elseif(AVALOHA_KIN_CHAINS)
  set(kin_chains ${AVALOHA_KIN_CHAINS})
else()
  message(STATUS "host/kin skipped: no sim/ to generate the chains and no AVALOHA_KIN_CHAINS given")
  return()
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
add_library(avaloha_kin STATIC kin/src/chain.cpp kin/src/ik.cpp kin/src/query.cpp ${kin_chains})
add_library(avaloha::kin ALIAS avaloha_kin)
target_include_directories(avaloha_kin PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/kin/include)
target_link_libraries(avaloha_kin PUBLIC Eigen3::Eigen PRIVATE avaloha::protocol avaloha_warnings)

# The loop's IK stage on the chains (a CartesianSolver for main() to hand to the loop).
add_library(avaloha_ik_stage STATIC ik_stage/src/kin_solver.cpp)
add_library(avaloha::ik_stage ALIAS avaloha_ik_stage)
target_include_directories(avaloha_ik_stage PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/ik_stage/include)
target_link_libraries(avaloha_ik_stage PUBLIC avaloha::host avaloha::kin PRIVATE avaloha_warnings)

# Teleoperation: the input's conventions and gate, and the teleop controller (hal/ interfaces,
# the loop and the chains only; its sources are handed in by the app layer).
add_library(avaloha_teleop STATIC teleop/src/teleop.cpp teleop/src/shared_control.cpp)
add_library(avaloha::teleop ALIAS avaloha_teleop)
target_include_directories(avaloha_teleop PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/teleop/include)
target_link_libraries(avaloha_teleop PUBLIC avaloha::host avaloha::kin PRIVATE avaloha_warnings)
