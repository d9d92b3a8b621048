# tests/: unit tests (protocol, hal, firmware-sim core), integration tests over real
# pseudo-terminals against the firmware-sim executable, benchmarks and fuzz targets.
find_package(GTest REQUIRED)
find_package(nlohmann_json REQUIRED)
include(GoogleTest)

# Every test program removes, when its tests pass, what they left in /tmp (support/tmp_cleanup.cpp).
add_library(avaloha_test_tmp_cleanup OBJECT support/tmp_cleanup.cpp)
target_link_libraries(avaloha_test_tmp_cleanup PRIVATE GTest::gtest avaloha_warnings)

function(avaloha_test name)
  add_executable(${name} ${ARGN} $<TARGET_OBJECTS:avaloha_test_tmp_cleanup>)
  target_link_libraries(${name} PRIVATE GTest::gtest_main GTest::gmock avaloha_warnings)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  # OpenMP workers that sleep instead of spinning (libtorch's): what `avaloha` gives
  # avaloha-learn, and what keeps a busy machine from slowing the ACT tests 6x.
  # <name>_TIMEOUT: a program whose tests run whole pipelines (the sweeps) may take longer.
  set(timeout 120)
  if(DEFINED ${name}_TIMEOUT)
    set(timeout ${${name}_TIMEOUT})
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT ${timeout}
                       ENVIRONMENT "OMP_WAIT_POLICY=PASSIVE")
endfunction()

avaloha_test(test_protocol unit/test_codec.cpp unit/test_parser.cpp unit/test_control_table.cpp)
target_link_libraries(test_protocol PRIVATE avaloha::protocol)

avaloha_test(test_hal unit/test_serial_port.cpp unit/test_json_file.cpp)
target_link_libraries(test_hal PRIVATE avaloha::hal_dxl avaloha::json_file)

avaloha_test(test_host_loop unit/test_host_loop.cpp)
target_link_libraries(test_host_loop PRIVATE avaloha::host)
if(TARGET avaloha::teleop)  # not in the fuzzing build
  avaloha_test(test_parallel_buses unit/test_parallel_buses.cpp)
  target_link_libraries(test_parallel_buses PRIVATE avaloha::host avaloha::teleop)
endif()

avaloha_test(test_parquet unit/test_parquet.cpp)
target_link_libraries(test_parquet PRIVATE avaloha::parquet avaloha_parquet_format)
target_include_directories(test_parquet PRIVATE ${PROJECT_SOURCE_DIR}/host/parquet/src)
# The same files through an independent reader (hyparquet, tests/parquet: npm at test time).
find_program(AVALOHA_NODE node)
if(AVALOHA_NODE)
  avaloha_test(test_parquet_hyparquet integration/test_parquet_hyparquet.cpp)
  target_link_libraries(test_parquet_hyparquet PRIVATE avaloha::parquet nlohmann_json::nlohmann_json)
  target_compile_definitions(test_parquet_hyparquet PRIVATE
                             AVALOHA_PARQUET_READER="${CMAKE_CURRENT_SOURCE_DIR}/parquet/read.mjs"
                             AVALOHA_PARQUET_DUCKDB="${CMAKE_CURRENT_SOURCE_DIR}/parquet/duckdb.mjs")
endif()

avaloha_test(test_episode_recorder unit/test_episode_recorder.cpp)
target_link_libraries(test_episode_recorder PRIVATE avaloha::record)

avaloha_test(test_uvc_camera unit/test_uvc_camera.cpp)
find_package(OpenCV 4 REQUIRED COMPONENTS core videoio)
target_link_libraries(test_uvc_camera PRIVATE avaloha::hal_uvc ${OpenCV_LIBS})

avaloha_test(test_telemetry unit/test_telemetry.cpp)
target_link_libraries(test_telemetry PRIVATE avaloha::telemetry avaloha::lcmtypes)

avaloha_test(test_act_core unit/test_act_core.cpp)
target_link_libraries(test_act_core PRIVATE avaloha::act_core)
if(TARGET avaloha_act)
  # ACT in libtorch (one TU: ~25 s to compile); sees the policy's insides for the model tests.
  avaloha_test(test_act unit/test_act.cpp)
  find_package(Torch REQUIRED)
  target_link_libraries(test_act PRIVATE avaloha::act ${TORCH_LIBRARIES})
  target_include_directories(test_act PRIVATE ${PROJECT_SOURCE_DIR}/host/act/src)
  # The same checkpoint through an independent PyTorch eager ACT (python3-torch).
  avaloha_test(test_act_reference integration/test_act_reference.cpp)
  target_link_libraries(test_act_reference PRIVATE avaloha::act nlohmann_json::nlohmann_json)
  target_compile_definitions(test_act_reference PRIVATE
                             AVALOHA_ACT_REFERENCE="${CMAKE_CURRENT_SOURCE_DIR}/integration/act_reference.py"
                             AVALOHA_CLI_EXE="")
endif()

avaloha_test(test_fwsim_core unit/test_servo_model.cpp)
target_link_libraries(test_fwsim_core PRIVATE avaloha::fwsim)

if(AVALOHA_SIM)
  avaloha_test(test_sim unit/test_sim.cpp)
  target_link_libraries(test_sim PRIVATE avaloha::sim)
  # host/kin against MuJoCo's kinematics of the same model.
  avaloha_test(test_host_loop_sim integration/test_host_loop_sim.cpp)
  target_link_libraries(test_host_loop_sim PRIVATE avaloha::host avaloha::sim avaloha::ik_stage)
  avaloha_test(test_kin_vs_mujoco unit/test_kin_vs_mujoco.cpp)
  target_link_libraries(test_kin_vs_mujoco PRIVATE avaloha::kin avaloha::sim)
endif()
if(TARGET avaloha_app)
  # The application layer called directly (run configs, the robot description, sessions).
  avaloha_test(test_app integration/test_app.cpp)
  target_link_libraries(test_app PRIVATE avaloha::app avaloha::hal_dxl)
  avaloha_test(test_teleop integration/test_teleop.cpp)
  target_link_libraries(test_teleop PRIVATE avaloha::app avaloha::kin avaloha::teleop)
  # Shared control through the session: takeover, hand-back, what the episode records.
  avaloha_test(test_shared_session integration/test_shared_session.cpp)
  target_link_libraries(test_shared_session PRIVATE avaloha::app avaloha::kin avaloha::teleop
                        avaloha::telemetry avaloha::lcmtypes)
  # The demonstrator taking over from disturbed mid-task states (the DAgger expert).
  set(test_recovery_TIMEOUT 600)  # 12 states, up to three plans each, on a busy machine
  avaloha_test(test_recovery integration/test_recovery.cpp)
  target_link_libraries(test_recovery PRIVATE avaloha::app)
  # DAgger through the session: takeovers on the rule, who commanded, bit for bit again.
  set(test_dagger_TIMEOUT 300)
  avaloha_test(test_dagger integration/test_dagger.cpp)
  target_link_libraries(test_dagger PRIVATE avaloha::app)
  if(TARGET avaloha_app_lerobot)  # teleop recorded straight into a LeRobot dataset
    target_link_libraries(test_teleop PRIVATE avaloha::app_lerobot avaloha::parquet)
    target_compile_definitions(test_teleop PRIVATE AVALOHA_WITH_LEROBOT=1)
  endif()
  if(TARGET avaloha-firmware-sim)  # the leader arms on firmware-sim's buses
    target_compile_definitions(test_teleop PRIVATE
                               AVALOHA_FWSIM_EXE="$<TARGET_FILE:avaloha-firmware-sim>")
    add_dependencies(test_teleop avaloha-firmware-sim)
  endif()
endif()
avaloha_test(test_browser_messages unit/test_browser_messages.cpp)
target_link_libraries(test_browser_messages PRIVATE avaloha::browser_messages)
if(TARGET avaloha_app_browser AND AVALOHA_TOOLS)
  # The headset page in Debian's chromium with IWER (tests/browser, npm at test time only).
  set(test_browser_TIMEOUT 400)
  avaloha_test(test_browser integration/test_browser.cpp)
  target_link_libraries(test_browser PRIVATE avaloha::app_browser avaloha::record avaloha::kin
                        avaloha::lcmtypes nlohmann_json::nlohmann_json)
  target_compile_definitions(test_browser PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>"
                             AVALOHA_BROWSER_TESTS="${PROJECT_SOURCE_DIR}/tests/browser")
  add_dependencies(test_browser avaloha avaloha-media)
  # The WebRTC peer alone: its stream decoded by OpenH264, its sockets read from /proc/net.
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(GST_TEST REQUIRED IMPORTED_TARGET gstreamer-1.0 gstreamer-app-1.0)
  avaloha_test(test_webrtc_peer integration/test_webrtc_peer.cpp)
  target_link_libraries(test_webrtc_peer PRIVATE avaloha::app_browser PkgConfig::GST_TEST
                        nlohmann_json::nlohmann_json)
endif()
if(TARGET avaloha_kin)
  avaloha_test(test_kin unit/test_kin.cpp)
  target_link_libraries(test_kin PRIVATE avaloha::kin)
  avaloha_test(test_kin_solver unit/test_kin_solver.cpp)
  target_link_libraries(test_kin_solver PRIVATE avaloha::ik_stage avaloha::protocol)
  avaloha_test(test_teleop_input unit/test_teleop_input.cpp unit/test_shared_control.cpp)
  target_link_libraries(test_teleop_input PRIVATE avaloha::teleop)
endif()

if(AVALOHA_TOOLS)
  set(fwsim_exe $<TARGET_FILE:avaloha-firmware-sim>)
  avaloha_test(test_bus_fwsim integration/test_bus_fwsim.cpp)
  avaloha_test(test_no_alloc integration/test_no_alloc.cpp)
  avaloha_test(test_dxl_cli integration/test_dxl_cli.cpp)
  avaloha_test(test_dxl_arm integration/test_dxl_arm.cpp)
  avaloha_test(test_dxl_tool integration/test_dxl_tool.cpp)
  if(NOT TARGET avaloha_app)
    # The bus-only build's avaloha has dxl and kin but no `run`.
    target_compile_definitions(test_dxl_cli PRIVATE AVALOHA_CLI_BUS_ONLY=1)
  endif()
  target_link_libraries(test_dxl_tool PRIVATE avaloha::servo_maintenance)
  foreach(t test_bus_fwsim test_no_alloc test_dxl_cli test_dxl_arm test_dxl_tool)
    target_link_libraries(${t} PRIVATE avaloha::hal_dxl avaloha::fwsim_process nlohmann_json::nlohmann_json)
    target_compile_definitions(${t} PRIVATE AVALOHA_FWSIM_EXE="${fwsim_exe}"
                               AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
    add_dependencies(${t} avaloha-firmware-sim avaloha)
  endforeach()
  if(TARGET avaloha_sim)
    avaloha_test(test_sim_cli integration/test_sim_cli.cpp)
    target_link_libraries(test_sim_cli PRIVATE nlohmann_json::nlohmann_json avaloha::record)
    target_compile_definitions(test_sim_cli PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>"
                               $<$<TARGET_EXISTS:avaloha_kin>:AVALOHA_WITH_KIN=1>)
    add_dependencies(test_sim_cli avaloha)
  endif()
  if(TARGET avaloha_sim AND TARGET avaloha_app_lerobot)
    # `avaloha dataset export --format lerobot` and `dataset info`: the eight rules, hyparquet.
    # The collected episodes and their export are made once, by a ctest fixture, and read by
    # every test (each test is a process of its own; run alone, the suite makes its own).
    set(lerobot_fixture ${CMAKE_CURRENT_BINARY_DIR}/lerobot_fixture)
    add_test(NAME lerobot_export_fixture
             COMMAND ${CMAKE_COMMAND} -DAVALOHA=$<TARGET_FILE:avaloha> -DDIR=${lerobot_fixture}
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/integration/lerobot_fixture.cmake)
    set_tests_properties(lerobot_export_fixture PROPERTIES FIXTURES_SETUP lerobot_export TIMEOUT 300)
    add_executable(test_lerobot_export integration/test_lerobot_export.cpp
                   $<TARGET_OBJECTS:avaloha_test_tmp_cleanup>)
    target_link_libraries(test_lerobot_export PRIVATE GTest::gtest_main avaloha_warnings
                          avaloha::app_lerobot avaloha::record avaloha::parquet
                          nlohmann_json::nlohmann_json)
    target_include_directories(test_lerobot_export PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_compile_definitions(test_lerobot_export PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>"
                               AVALOHA_LEROBOT_FIXTURE="${lerobot_fixture}"
                               $<$<BOOL:${AVALOHA_NODE}>:AVALOHA_PARQUET_READER="${CMAKE_CURRENT_SOURCE_DIR}/parquet/read.mjs">
                               $<$<BOOL:${AVALOHA_NODE}>:AVALOHA_PARQUET_DUCKDB="${CMAKE_CURRENT_SOURCE_DIR}/parquet/duckdb.mjs">)
    gtest_discover_tests(test_lerobot_export DISCOVERY_TIMEOUT 30
                         PROPERTIES TIMEOUT 120 FIXTURES_REQUIRED lerobot_export)
    add_dependencies(test_lerobot_export avaloha avaloha-media)
    if(TARGET avaloha_app_lerobot_train)
      add_executable(test_lerobot_train integration/test_lerobot_train.cpp
                     $<TARGET_OBJECTS:avaloha_test_tmp_cleanup>)
      target_link_libraries(test_lerobot_train PRIVATE GTest::gtest_main avaloha_warnings
                            avaloha::app_lerobot_train avaloha::act)
      target_include_directories(test_lerobot_train PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
      target_compile_definitions(test_lerobot_train PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>"
                                 AVALOHA_LEROBOT_FIXTURE="${lerobot_fixture}")
      gtest_discover_tests(test_lerobot_train DISCOVERY_TIMEOUT 30
                           PROPERTIES TIMEOUT 120 FIXTURES_REQUIRED lerobot_export
                           ENVIRONMENT "OMP_WAIT_POLICY=PASSIVE")
      add_dependencies(test_lerobot_train avaloha avaloha-learn)
    endif()
  endif()
  if(TARGET avaloha_sim)
    # HIL lockstep, recording and faults through `avaloha run` and the loop itself.
    avaloha_test(test_hil integration/test_hil.cpp)
    target_link_libraries(test_hil PRIVATE avaloha::hal_dxl avaloha::host avaloha::record
                          avaloha::fwsim_process nlohmann_json::nlohmann_json ${OpenCV_LIBS})
    target_compile_definitions(test_hil PRIVATE AVALOHA_FWSIM_EXE="${fwsim_exe}"
                               AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>"
                               AVALOHA_CHECK_EPISODE="${CMAKE_CURRENT_SOURCE_DIR}/integration/check_episode.py")
    add_dependencies(test_hil avaloha-firmware-sim avaloha)
    # SIGKILL at random moments on sim and hil, recovery, a file size limit: the recording's
    # promise that a crash loses at most a second.
    avaloha_test(test_recording_crash integration/test_recording_crash.cpp)
    target_link_libraries(test_recording_crash PRIVATE avaloha::record nlohmann_json::nlohmann_json
                          avaloha::lcmtypes ${OpenCV_LIBS})
    target_compile_definitions(test_recording_crash PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
    add_dependencies(test_recording_crash avaloha-firmware-sim avaloha)
    # `avaloha bringup` of the AV arm against firmware-sim, and the loop's arm loading its file.
    avaloha_test(test_bringup integration/test_bringup.cpp)
    target_link_libraries(test_bringup PRIVATE avaloha::hal_dxl avaloha::fwsim_process avaloha::app_bringup
                          nlohmann_json::nlohmann_json ${OpenCV_LIBS})
    target_compile_definitions(test_bringup PRIVATE AVALOHA_FWSIM_EXE="${fwsim_exe}"
                               AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
    add_dependencies(test_bringup avaloha-firmware-sim avaloha)
    if(TARGET avaloha_act)
      avaloha_test(test_act_cli integration/test_act_cli.cpp)
      target_link_libraries(test_act_cli PRIVATE nlohmann_json::nlohmann_json)
      target_compile_definitions(test_act_cli PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
      add_dependencies(test_act_cli avaloha)
      set(test_sweep_TIMEOUT 600)  # whole tiny sweeps: 40-70 s idle, several times that when busy
      avaloha_test(test_sweep integration/test_sweep.cpp)
      target_link_libraries(test_sweep PRIVATE avaloha::app_sweep nlohmann_json::nlohmann_json)
      target_compile_definitions(test_sweep PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
      add_dependencies(test_sweep avaloha)
    endif()
    avaloha_test(test_bench integration/test_bench.cpp)
    target_link_libraries(test_bench PRIVATE nlohmann_json::nlohmann_json)
    target_compile_definitions(test_bench PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
    add_dependencies(test_bench avaloha-firmware-sim avaloha)
  endif()
  if(TARGET avaloha_sim AND TARGET avaloha_kin)
    avaloha_test(test_collect integration/test_collect.cpp)
    target_link_libraries(test_collect PRIVATE nlohmann_json::nlohmann_json)
    target_compile_definitions(test_collect PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>"
                               AVALOHA_CHECK_EPISODE="${CMAKE_CURRENT_SOURCE_DIR}/integration/check_episode.py")
    add_dependencies(test_collect avaloha)
  endif()
  if(TARGET avaloha_kin)
    avaloha_test(test_kin_cli integration/test_kin_cli.cpp)
    target_link_libraries(test_kin_cli PRIVATE nlohmann_json::nlohmann_json)
    target_compile_definitions(test_kin_cli PRIVATE AVALOHA_CLI_EXE="$<TARGET_FILE:avaloha>")
    add_dependencies(test_kin_cli avaloha)
  endif()
  add_test(NAME independent_client
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/integration/independent_client.py
                   ${fwsim_exe})
  set_tests_properties(independent_client PROPERTIES TIMEOUT 60)
endif()

if(AVALOHA_BENCH AND AVALOHA_TOOLS)
  add_subdirectory(bench)
endif()
# Fuzz targets: each is a libFuzzer target in the fuzz build and, in every build, a test that
# replays its corpus (tests/fuzz/corpus/<name>). Each needs what it links, so the list depends
# on what this build has (the fuzz and sanitizer builds have no MuJoCo and no libtorch).
set(AVALOHA_FUZZ_TARGETS status_parser fwsim_chain fwsim_commands calibration safetensors
    lerobot_config episode_reader run_config browser_messages parquet)
# The run config reader is one file with no dependency on the backends.
set(AVALOHA_FUZZ_EXTRA_run_config ${PROJECT_SOURCE_DIR}/host/app/session/src/run_config.cpp)
set(AVALOHA_FUZZ_EXTRA_browser_messages ${PROJECT_SOURCE_DIR}/host/app/browser_messages/src/messages.cpp)
function(avaloha_fuzz_link target name)
  if(name STREQUAL "status_parser")
    target_link_libraries(${target} PRIVATE avaloha::protocol)
  elseif(name MATCHES "^fwsim_")
    target_link_libraries(${target} PRIVATE avaloha::fwsim)
  elseif(name STREQUAL "calibration")
    target_link_libraries(${target} PRIVATE avaloha::hal_dxl)
  elseif(name STREQUAL "safetensors" OR name STREQUAL "lerobot_config")
    target_link_libraries(${target} PRIVATE avaloha::act_core)
  elseif(name STREQUAL "episode_reader")
    find_package(HDF5 REQUIRED COMPONENTS C)
    target_link_libraries(${target} PRIVATE avaloha::record HDF5::HDF5)
  elseif(name STREQUAL "browser_messages")
    find_package(Eigen3 3.4 REQUIRED NO_MODULE)
    target_include_directories(${target} PRIVATE ${PROJECT_SOURCE_DIR}/host/app/browser_messages/include
                               ${PROJECT_SOURCE_DIR}/host/teleop/include
                               ${PROJECT_SOURCE_DIR}/host/kin/include)
    target_link_libraries(${target} PRIVATE avaloha::host Eigen3::Eigen nlohmann_json::nlohmann_json)
  elseif(name STREQUAL "parquet")
    target_link_libraries(${target} PRIVATE avaloha::parquet)
  elseif(name STREQUAL "run_config")
    target_include_directories(${target} PRIVATE ${PROJECT_SOURCE_DIR}/host/app/session/include
                               ${PROJECT_SOURCE_DIR}/host/app/errors/include)
    target_link_libraries(${target} PRIVATE avaloha::json_file avaloha::protocol avaloha::host)
  endif()
endfunction()
if(AVALOHA_FUZZ)
  add_subdirectory(fuzz)
endif()
foreach(t ${AVALOHA_FUZZ_TARGETS})
  add_executable(replay_${t} fuzz/fuzz_${t}.cpp fuzz/corpus_replay.cpp ${AVALOHA_FUZZ_EXTRA_${t}})
  target_link_libraries(replay_${t} PRIVATE avaloha_warnings)
  avaloha_fuzz_link(replay_${t} ${t})
  add_test(NAME fuzz_corpus_${t} COMMAND replay_${t} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${t})
endforeach()

# The arrows of docs/ARCHITECTURE.md, enforced by the build: a source that links like host/'s
# libraries cannot include a backend. Each probe is built on its own by a test; the wrong ones
# must fail for want of the header, the control must compile.
foreach(probe dxl sim robot)
  add_library(layering_probe_${probe} OBJECT EXCLUDE_FROM_ALL layering/host_includes_${probe}.cpp)
  target_link_libraries(layering_probe_${probe} PRIVATE avaloha::host avaloha::record
                        avaloha::telemetry)
  add_test(NAME layering_host_includes_${probe}
           COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR} --target layering_probe_${probe})
endforeach()
set_tests_properties(layering_host_includes_dxl PROPERTIES
                     PASS_REGULAR_EXPRESSION "hal/dxl_arm.hpp: No such file")
set_tests_properties(layering_host_includes_sim PROPERTIES
                     PASS_REGULAR_EXPRESSION "sim/robot.hpp: No such file")
set_tests_properties(layering_host_includes_dxl layering_host_includes_sim
                     layering_host_includes_robot PROPERTIES RUN_SERIAL TRUE)
