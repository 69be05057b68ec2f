find_package(Catch2 2 REQUIRED)
add_executable(fitmat_tests
  unit/main.cpp
  unit/test_ply.cpp
  unit/test_experiment.cpp
  unit/test_grids.cpp
  unit/test_metrics.cpp
  unit/test_synth.cpp
  unit/test_cli.cpp
  unit/test_engine.cpp
  unit/test_export.cpp
  unit/test_diagnose.cpp
  unit/test_knife_edge.cpp
  unit/test_batch.cpp
  unit/test_transfer.cpp
  unit/test_physical.cpp
  unit/test_minimize.cpp
  unit/test_off_family.cpp
  unit/test_faults.cpp)
add_dependencies(fitmat_tests fitmat)
target_link_libraries(fitmat_tests PRIVATE fitmat::core Catch2::Catch2 OpenImageIO::OpenImageIO OpenMP::OpenMP_CXX fitmat_warnings)
target_compile_definitions(fitmat_tests PRIVATE
  FITMAT_CLI="$<TARGET_FILE:fitmat>"
  FITMAT_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
include(Catch)
# A test that needs a device it does not find exits with 77, which ctest reports as skipped.
catch_discover_tests(fitmat_tests PROPERTIES SKIP_RETURN_CODE 77 ENVIRONMENT FITMAT_TEST_SKIP_CODE=77)

# The C API through libfitmat.so alone.
add_executable(fitmat_capi_tests unit/main.cpp capi/test_capi.cpp)
add_dependencies(fitmat_capi_tests fitmat)
target_link_libraries(fitmat_capi_tests PRIVATE fitmat::capi Catch2::Catch2 nlohmann_json::nlohmann_json fitmat_warnings)
target_compile_definitions(fitmat_capi_tests PRIVATE FITMAT_CLI="$<TARGET_FILE:fitmat>")
catch_discover_tests(fitmat_capi_tests TEST_PREFIX "capi: ")

# The public header is strict C99.
add_library(fitmat_c99_header OBJECT capi/c99_header.c)
target_include_directories(fitmat_c99_header PRIVATE ${PROJECT_SOURCE_DIR}/capi/include)
set_target_properties(fitmat_c99_header PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(fitmat_c99_header PRIVATE -pedantic -Wall -Wextra -Werror)
add_test(NAME "capi: header compiles as C99 with -pedantic -Wall -Werror"
  COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR} --target fitmat_c99_header)

# Only fm_* symbols leave libfitmat.so.
add_test(NAME "capi: libfitmat.so exports only fm_* symbols"
  COMMAND ${CMAKE_COMMAND} -DLIB=$<TARGET_FILE:fitmat_capi> -P ${CMAKE_CURRENT_SOURCE_DIR}/capi/exported_symbols.cmake)

# The embedding example, on a material the CLI fits.
add_executable(embed_sensor ${PROJECT_SOURCE_DIR}/examples/embed_sensor.c)
set_target_properties(embed_sensor PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
target_link_libraries(embed_sensor PRIVATE fitmat::capi m)
if(FITMAT_SANITIZE)
  # libfitmat.so's UBSan checks need the C++ runtime of the sanitizers, which a C link omits.
  set_target_properties(embed_sensor PROPERTIES LINKER_LANGUAGE CXX)
endif()
set(embed_dir ${CMAKE_CURRENT_BINARY_DIR}/embed)
add_test(NAME "example: fit a material for embed_sensor"
  COMMAND sh -c "rm -rf '${embed_dir}' && mkdir -p '${embed_dir}' && '$<TARGET_FILE:fitmat>' synth '${embed_dir}/scan' --steps 30 --subrays 4 > /dev/null && '$<TARGET_FILE:fitmat>' fit '${embed_dir}/scan' --out '${embed_dir}/material' --grid 4 --folds 0 --no-correct > /dev/null")
set_tests_properties("example: fit a material for embed_sensor" PROPERTIES FIXTURES_SETUP embed_material)
add_test(NAME "example: embed_sensor runs a simulator loop on the material"
  COMMAND embed_sensor ${embed_dir}/material 3)
set_tests_properties("example: embed_sensor runs a simulator loop on the material" PROPERTIES
  FIXTURES_REQUIRED embed_material PASS_REGULAR_EXPRESSION "frame 2: 4096 hits")
if(FITMAT_FUZZ)
  add_subdirectory(fuzz)
endif()

# The tree itself: lib/fitmat's layers, and docs/cli.md against every command's --help.
add_test(NAME "layering: no lower layer of lib/fitmat includes a higher one"
  COMMAND ${CMAKE_COMMAND} -DSOURCE=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/layering.cmake)
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME "docs: cli.md holds every command's --help"
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/cli_doc.py $<TARGET_FILE:fitmat> --check)
