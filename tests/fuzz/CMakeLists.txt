# libFuzzer targets (clang, -DAVALOHA_FUZZ=ON). .ci/run runs each for a bounded time; every build
# replays their corpora as tests (tests/CMakeLists.txt). The list and the libraries each needs:
# avaloha_fuzz_link() in tests/CMakeLists.txt.
foreach(t ${AVALOHA_FUZZ_TARGETS})
  add_executable(fuzz_${t} fuzz_${t}.cpp ${AVALOHA_FUZZ_EXTRA_${t}})
  target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
  avaloha_fuzz_link(fuzz_${t} ${t})
endforeach()
