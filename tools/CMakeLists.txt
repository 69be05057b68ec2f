add_executable(fitmat
  fitmat/main.cpp
  fitmat/cmd_synth.cpp
  fitmat/cmd_grids.cpp
  fitmat/cmd_bench.cpp
  fitmat/cmd_fit.cpp
  fitmat/cmd_simulate.cpp
  fitmat/cmd_diagnose.cpp
  fitmat/cmd_batch.cpp
  fitmat/cmd_calibrate.cpp)
# Every command but synth and bench goes through the C API (libfitmat.so) by fitmat.hpp.
target_link_libraries(fitmat PRIVATE fitmat::capi fitmat::core CLI11::CLI11 OpenMP::OpenMP_CXX fitmat_warnings)
set_target_properties(fitmat PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
install(TARGETS fitmat RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
