# The whole product: every front end (capi/, bindings/, tools/) links this.
# Headers are included rooted as <fitmat/<folder>/<file>.h>; the build tree exposes lib/
# under that name through a link, the install tree copies it.
set(FITMAT_INCLUDE_ROOT ${CMAKE_BINARY_DIR}/include)
file(MAKE_DIRECTORY ${FITMAT_INCLUDE_ROOT})
file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR} ${FITMAT_INCLUDE_ROOT}/fitmat SYMBOLIC)

configure_file(core/version.h.in ${FITMAT_INCLUDE_ROOT}/fitmat_version.h @ONLY)

add_library(fitmat_core
  core/atomic_output.cpp
  scan/experiment.cpp
  scan/ply.cpp
  scan/dataset.cpp
  grid/grid_spec.cpp
  grid/intensity_grid.cpp
  grid/metrics.cpp
  grid/grid_json.cpp
  report/heatmap.cpp
  report/grid_figures.cpp
  synth/materials.cpp
  synth/scene.cpp
  synth/synth.cpp
)
add_library(fitmat::core ALIAS fitmat_core)
set_target_properties(fitmat_core PROPERTIES OUTPUT_NAME fitmat_core EXPORT_NAME core)
target_include_directories(fitmat_core PUBLIC
  $<BUILD_INTERFACE:${FITMAT_INCLUDE_ROOT}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(fitmat_core
  PUBLIC nlohmann_json::nlohmann_json glm::glm
  PRIVATE fitmat_warnings opencv_core opencv_imgproc opencv_imgcodecs OpenImageIO::OpenImageIO OpenMP::OpenMP_CXX)

install(TARGETS fitmat_core fitmat_warnings EXPORT fitmatTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/fitmat
  FILES_MATCHING PATTERN "*.h")
install(FILES ${FITMAT_INCLUDE_ROOT}/fitmat_version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
