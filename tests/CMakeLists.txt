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
  unit/test_export.cpp)
add_dependencies(fitmat_tests fitmat)
target_link_libraries(fitmat_tests PRIVATE fitmat::core Catch2::Catch2 OpenImageIO::OpenImageIO fitmat_warnings)
target_compile_definitions(fitmat_tests PRIVATE
  FITMAT_CLI="$<TARGET_FILE:fitmat>"
  FITMAT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
include(Catch)
catch_discover_tests(fitmat_tests)
