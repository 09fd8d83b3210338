# Fuzz targets for the parsers a user feeds: sequence files, rays files, mesh files, AFF scenes.
# Always: fuzz_replay_<name>, the target with a plain main that replays the seed corpus and every
# regression input under ctest. With -DDEFORMRAY_FUZZ=ON and clang: fuzz_<name>, the libFuzzer
# binary (tools/ci-fuzz.sh runs each for a bounded time).
foreach(name sequence rays mesh aff)
  add_executable(fuzz_replay_${name} fuzz_${name}.cpp replay.cpp)
  target_compile_options(fuzz_replay_${name} PRIVATE ${DR_WARNINGS})
  target_link_libraries(fuzz_replay_${name} PRIVATE deformray_core)
  set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
    list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
  endif()
  add_test(NAME fuzz_replay_${name} COMMAND fuzz_replay_${name} ${inputs})
  # A regression may be a hang: fail it in bounded time.
  set_tests_properties(fuzz_replay_${name} PROPERTIES TIMEOUT 120)
  if(DEFORMRAY_FUZZ)
    add_executable(fuzz_${name} fuzz_${name}.cpp)
    target_link_libraries(fuzz_${name} PRIVATE deformray_core)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  endif()
endforeach()
