# tests/: unit tests (protocol, hal, firmware-sim core), integration tests over real
# pseudo-terminals against the firmware-sim executable, benchmarks and fuzz targets.
find_package(GTest REQUIRED)
include(GoogleTest)

function(avaloha_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE GTest::gtest_main GTest::gmock avaloha_warnings)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120)
endfunction()

avaloha_test(test_protocol unit/test_codec.cpp unit/test_parser.cpp unit/test_control_table.cpp)
target_link_libraries(test_protocol PRIVATE avaloha::protocol)
