# libFuzzer harnesses, built with clang when FITMAT_FUZZ is on: scripts/sanitize.sh
# builds them into build-san/ with AddressSanitizer and UBSan. Each also becomes a ctest
# test that runs its committed corpus (seeds and every past finding, regressions/) once.
foreach(h ply experiment material scan_memory)
  add_executable(fuzz_${h} fuzz_${h}.cpp)
  target_link_libraries(fuzz_${h} PRIVATE fitmat::core fitmat::capi fitmat_warnings)
  target_link_options(fuzz_${h} PRIVATE -fsanitize=fuzzer)
  set(dirs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${h})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${h})
    list(APPEND dirs ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${h})
  endif()
  add_test(NAME "fuzz corpus: ${h}" COMMAND fuzz_${h} -runs=0 ${dirs})
endforeach()
