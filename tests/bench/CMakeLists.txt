# Benchmarks (Google Benchmark): figures printed next to their references as ratios.
# Recorded in docs/BENCHMARKS.md; never run as tests.
find_package(benchmark REQUIRED)
add_executable(bench_codec bench_codec.cpp)
target_link_libraries(bench_codec PRIVATE avaloha::hal_dxl benchmark::benchmark avaloha_warnings)
add_executable(bench_bus_roundtrip bench_bus_roundtrip.cpp)
target_link_libraries(bench_bus_roundtrip PRIVATE avaloha::hal_dxl avaloha::fwsim_process
                      benchmark::benchmark avaloha_warnings)
target_compile_definitions(bench_bus_roundtrip PRIVATE
                           AVALOHA_FWSIM_EXE="$<TARGET_FILE:avaloha-firmware-sim>")
add_dependencies(bench_bus_roundtrip avaloha-firmware-sim)

if(TARGET avaloha_sim)
  add_executable(bench_sim bench_sim.cpp)
  target_link_libraries(bench_sim PRIVATE avaloha::sim benchmark::benchmark avaloha_warnings)
  add_executable(bench_hil bench_hil.cpp)
  target_link_libraries(bench_hil PRIVATE avaloha::sim avaloha::host avaloha::hal_dxl
                        avaloha::fwsim_process avaloha_warnings)
  target_compile_definitions(bench_hil PRIVATE
                             AVALOHA_FWSIM_EXE="$<TARGET_FILE:avaloha-firmware-sim>")
  add_dependencies(bench_hil avaloha-firmware-sim)
endif()

if(TARGET avaloha_kin)
  # orocos KDL is the well-known solver our IK is measured against (liborocos-kdl-dev).
  find_package(orocos_kdl REQUIRED)
  add_executable(bench_ik bench_ik.cpp)
  target_include_directories(bench_ik SYSTEM PRIVATE ${orocos_kdl_INCLUDE_DIRS})
  target_link_libraries(bench_ik PRIVATE avaloha::kin ${orocos_kdl_LIBRARIES} benchmark::benchmark
                        avaloha_warnings)
endif()

if(TARGET avaloha_app_lerobot)
  # The MP4 encoder alone, the export benchmark's reference (bench_export.py).
  add_executable(bench_mp4 bench_mp4.cpp)
  target_link_libraries(bench_mp4 PRIVATE avaloha::app_lerobot avaloha::record avaloha_warnings)
endif()
add_executable(bench_loop_jitter bench_loop_jitter.cpp)
target_link_libraries(bench_loop_jitter PRIVATE avaloha::host avaloha_warnings)


if(TARGET avaloha_act)
  add_executable(bench_act bench_act.cpp)
  target_link_libraries(bench_act PRIVATE avaloha::act
                        nlohmann_json::nlohmann_json avaloha_warnings)
  target_compile_definitions(bench_act PRIVATE
                             AVALOHA_ACT_REFERENCE="${PROJECT_SOURCE_DIR}/tests/integration/act_reference.py")
endif()
