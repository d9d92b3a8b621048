# Benchmarks (Google Benchmark): figures printed next to their references as ratios.
# Recorded in docs/BENCHMARKS.md; never run as tests.
find_package(benchmark REQUIRED)
add_executable(bench_codec bench_codec.cpp)
target_link_libraries(bench_codec PRIVATE avaloha::hal benchmark::benchmark avaloha_warnings)
add_executable(bench_bus_roundtrip bench_bus_roundtrip.cpp)
target_link_libraries(bench_bus_roundtrip PRIVATE avaloha::hal avaloha_tools_support
                      benchmark::benchmark avaloha_warnings)
target_compile_definitions(bench_bus_roundtrip PRIVATE
                           AVALOHA_FWSIM_EXE="$<TARGET_FILE:avaloha-firmware-sim>")
add_dependencies(bench_bus_roundtrip avaloha-firmware-sim)

if(TARGET avaloha_sim)
  add_executable(bench_sim bench_sim.cpp)
  target_link_libraries(bench_sim PRIVATE avaloha::sim benchmark::benchmark avaloha_warnings)
endif()
