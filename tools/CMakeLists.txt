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
set_target_properties(avaloha PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
