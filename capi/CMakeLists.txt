# libfitmat.so: the C API (include/fitmat/fitmat.h) over the static core. Only fm_*
# symbols are exported (fitmat.map); everything of the core stays inside.
add_library(fitmat_capi SHARED fitmat_capi.cpp)
set_target_properties(fitmat_capi PROPERTIES OUTPUT_NAME fitmat EXPORT_NAME capi
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_include_directories(fitmat_capi PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(fitmat_capi PRIVATE fitmat::core fitmat_warnings OpenMP::OpenMP_CXX)
target_link_options(fitmat_capi PRIVATE "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/fitmat.map"
  "LINKER:--exclude-libs,ALL")
set_property(TARGET fitmat_capi APPEND PROPERTY LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fitmat.map)
add_library(fitmat::capi ALIAS fitmat_capi)
install(TARGETS fitmat_capi EXPORT fitmatTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(FILES include/fitmat/fitmat.h include/fitmat/fitmat.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/fitmat)
