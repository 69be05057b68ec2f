# The whole product: every front end (capi/, bindings/, tools/) links this.
# Headers are included rooted as <fitmat/<folder>/<file>.h>; the build tree exposes lib/
# under that name through a link, the install tree copies it.
set(FITMAT_INCLUDE_ROOT ${CMAKE_BINARY_DIR}/include)
file(MAKE_DIRECTORY ${FITMAT_INCLUDE_ROOT})
file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR} ${FITMAT_INCLUDE_ROOT}/fitmat SYMBOLIC)

# The measured retro-reflection curves (data/README.md), built into the library for
# `fitmat synth --material measured:NAME`.
set(FITMAT_MEASURED_CSV_FILE ${PROJECT_SOURCE_DIR}/data/measured_retro_curves.csv)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${FITMAT_MEASURED_CSV_FILE})
file(READ ${FITMAT_MEASURED_CSV_FILE} FITMAT_MEASURED_CSV)
configure_file(synth/measured_data.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/measured_data.cpp @ONLY)

configure_file(core/version.h.in ${FITMAT_INCLUDE_ROOT}/fitmat_version.h @ONLY)

add_library(fitmat_core
  core/atomic_output.cpp
  core/minimize.cpp
  core/parallel.cpp
  scan/experiment.cpp
  scan/ply.cpp
  scan/dataset.cpp
  grid/grid_spec.cpp
  grid/intensity_grid.cpp
  grid/metrics.cpp
  grid/grid_json.cpp
  report/heatmap.cpp
  report/grid_figures.cpp
  report/fit_report.cpp
  report/diagnosis_report.cpp
  synth/materials.cpp
  synth/measured.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/generated/measured_data.cpp
  synth/scene.cpp
  synth/synth.cpp
  scan/turntable.cpp
  model/bsdf.cpp
  engine/layout.cpp
  engine/engine.cpp
  engine/bench.cpp
  fit/grid_search.cpp
  fit/factors.cpp
  fit/optimize.cpp
  fit/fit.cpp
  fit/simulate.cpp
  fit/evaluate.cpp
  fit/corrections.cpp
  fit/calibrate.cpp
  batch/batch.cpp
  export/identifier.cpp
  diagnose/model.cpp
  diagnose/problem.cpp
  diagnose/diagnose.cpp
  diagnose/physical_base.cpp
  diagnose/unexplained.cpp
  diagnose/knife_edge.cpp
  diagnose/effects/detection_threshold.cpp
  diagnose/effects/saturation.cpp
  diagnose/effects/angle_offset.cpp
  diagnose/effects/holder_tilt.cpp
  diagnose/effects/specular_lobe.cpp
  diagnose/effects/beam_divergence.cpp
  diagnose/effects/subcell_feature.cpp
  export/mdl_writer.cpp
  engine/cpu/cpu_engine.cpp
  engine/vulkan/context.cpp
  engine/vulkan/shaders.cpp
  engine/vulkan/vulkan_engine.cpp
)

# The CPU kernels, compiled twice: threaded and vectorised, and the plain scalar
# single-thread baseline that `fitmat bench` measures against.
add_library(fitmat_kernel_simd OBJECT engine/cpu/cpu_kernels.cpp)
# One parameter set per vector lane: 16 where the machine has AVX-512 (cpu_kernels.cpp).
target_compile_definitions(fitmat_kernel_simd PRIVATE FITMAT_KERNEL_NS=simd FITMAT_KERNEL_THREADS=1 FITMAT_KERNEL_WIDE=1)
target_compile_options(fitmat_kernel_simd PRIVATE -O3 -ffast-math
  $<$<BOOL:${FITMAT_NATIVE}>:-march=native -mprefer-vector-width=512>)
target_link_libraries(fitmat_kernel_simd PRIVATE OpenMP::OpenMP_CXX)
# clang (the sanitizer builds) reports each `omp simd` loop it leaves scalar; GCC's
# -fopt-info-vec is where the vectorisation is checked.
target_compile_options(fitmat_kernel_simd PRIVATE $<$<CXX_COMPILER_ID:Clang>:-Wno-pass-failed>)
add_library(fitmat_kernel_scalar OBJECT engine/cpu/cpu_kernels.cpp)
target_compile_definitions(fitmat_kernel_scalar PRIVATE FITMAT_KERNEL_NS=scalar)
# The same instruction set as the simd build (FMA, where the machine has it), so that
# the ratio measures vectorisation and threads, not the ISA.
target_compile_options(fitmat_kernel_scalar PRIVATE -O2 -fno-tree-vectorize
  $<$<BOOL:${FITMAT_NATIVE}>:-march=native>)
foreach(k fitmat_kernel_simd fitmat_kernel_scalar)
  target_include_directories(${k} PRIVATE ${FITMAT_INCLUDE_ROOT} ${PROJECT_SOURCE_DIR}/shaders)
  target_link_libraries(${k} PRIVATE nlohmann_json::nlohmann_json glm::glm fitmat_warnings)
endforeach()
target_sources(fitmat_core PRIVATE $<TARGET_OBJECTS:fitmat_kernel_simd> $<TARGET_OBJECTS:fitmat_kernel_scalar>)
# The per-hit evaluation's CPU path is vectorised over hits like the kernels (without
# -ffast-math: it tests its inputs for NaN and infinity).
set_source_files_properties(fit/evaluate.cpp PROPERTIES COMPILE_OPTIONS
  "-fno-trapping-math;-fno-math-errno;-ffp-contract=off;$<$<BOOL:${FITMAT_NATIVE}>:-march=native;-mprefer-vector-width=256>")
# The Vulkan engine's copy of the grids out of the device's layout transposes them in AVX
# registers where the machine has them (engine/lanes.h).
set_source_files_properties(engine/vulkan/vulkan_engine.cpp PROPERTIES COMPILE_OPTIONS
  "$<$<BOOL:${FITMAT_NATIVE}>:-march=native;-mprefer-vector-width=256>")
fitmat_embed_shaders(TARGET fitmat_core SOURCES trace.comp beams.comp grid.comp evaluate.comp)
add_library(fitmat::core ALIAS fitmat_core)
set_target_properties(fitmat_core PROPERTIES OUTPUT_NAME fitmat_core EXPORT_NAME core)
target_include_directories(fitmat_core PUBLIC
  $<BUILD_INTERFACE:${FITMAT_INCLUDE_ROOT}>
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/shaders>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(fitmat_core
  PUBLIC nlohmann_json::nlohmann_json glm::glm Vulkan::Vulkan
  PRIVATE NLopt::nlopt OpenSSL::Crypto fitmat_warnings opencv_core opencv_imgproc opencv_imgcodecs opencv_photo OpenImageIO::OpenImageIO OpenMP::OpenMP_CXX)

install(TARGETS fitmat_core fitmat_warnings EXPORT fitmatTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/fitmat
  FILES_MATCHING PATTERN "*.h")
install(FILES ${FITMAT_INCLUDE_ROOT}/fitmat_version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
# The GLSL/C++ shared kernel headers that lib/engine/kernel.h includes.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/shaders/fm DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
