# libFuzzer targets (clang, -DAVALOHA_FUZZ=ON). .ci/run runs each for a bounded time.
foreach(t fuzz_status_parser fuzz_fwsim_chain)
  add_executable(${t} ${t}.cpp)
  target_compile_options(${t} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(${t} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
target_link_libraries(fuzz_status_parser PRIVATE avaloha::protocol)
target_link_libraries(fuzz_fwsim_chain PRIVATE avaloha::fwsim)
