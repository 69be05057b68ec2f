# The whole product: every front end (capi/, bindings/, tools/) links this.
# Headers are included rooted as <fitmat/<folder>/<file>.h>, which is their path under
# lib/, the include root. The build's generated headers (fitmat_version.h) lie in
# FITMAT_GENERATED_INCLUDE.
set(FITMAT_GENERATED_INCLUDE ${CMAKE_BINARY_DIR}/include)
file(MAKE_DIRECTORY ${FITMAT_GENERATED_INCLUDE})
# Only generated headers live there: a link named fitmat, left by an older configuration of
# this build folder, would let an include resolve outside lib/.
if(IS_SYMLINK ${FITMAT_GENERATED_INCLUDE}/fitmat)
  file(REMOVE ${FITMAT_GENERATED_INCLUDE}/fitmat)
endif()

# The measured retro-reflection curves (data/README.md), built into the library for
# `fitmat synth --material measured:NAME`.
set(FITMAT_MEASURED_CSV_FILE ${PROJECT_SOURCE_DIR}/data/measured_retro_curves.csv)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${FITMAT_MEASURED_CSV_FILE})
file(READ ${FITMAT_MEASURED_CSV_FILE} FITMAT_MEASURED_CSV)
configure_file(fitmat/synth/measured_data.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/measured_data.cpp @ONLY)

configure_file(fitmat/core/version.h.in ${FITMAT_GENERATED_INCLUDE}/fitmat_version.h @ONLY)

add_library(fitmat_core
  fitmat/core/atomic_output.cpp
  fitmat/core/minimize.cpp
  fitmat/core/parallel.cpp
  fitmat/scan/experiment.cpp
  fitmat/scan/ply.cpp
  fitmat/scan/dataset.cpp
  fitmat/grid/grid_spec.cpp
  fitmat/grid/intensity_grid.cpp
  fitmat/grid/metrics.cpp
  fitmat/grid/grid_json.cpp
  fitmat/report/heatmap.cpp
  fitmat/report/grid_figures.cpp
  fitmat/report/fit_report.cpp
  fitmat/report/fit_json.cpp
  fitmat/report/diagnosis_json.cpp
  fitmat/report/result_json.cpp
  fitmat/report/diagnosis_report.cpp
  fitmat/synth/materials.cpp
  fitmat/synth/measured.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/generated/measured_data.cpp
  fitmat/synth/scene.cpp
  fitmat/synth/synth.cpp
  fitmat/scan/turntable.cpp
  fitmat/model/bsdf.cpp
  fitmat/model/material.cpp
  fitmat/engine/layout.cpp
  fitmat/engine/ray_hits.cpp
  fitmat/engine/engine.cpp
  fitmat/bench/bench.cpp
  fitmat/fit/grid_search.cpp
  fitmat/fit/factors.cpp
  fitmat/fit/optimize.cpp
  fitmat/fit/fit.cpp
  fitmat/fit/base_problem.cpp
  fitmat/simulate/scan_material.cpp
  fitmat/simulate/evaluate_hits.cpp
  fitmat/model/corrections.cpp
  fitmat/fit/calibrate.cpp
  fitmat/fit/fit_scan.cpp
  fitmat/batch/batch.cpp
  fitmat/export/identifier.cpp
  fitmat/diagnose/model.cpp
  fitmat/diagnose/problem.cpp
  fitmat/diagnose/diagnose.cpp
  fitmat/diagnose/physical_base.cpp
  fitmat/diagnose/relative_scale.cpp
  fitmat/diagnose/unexplained.cpp
  fitmat/diagnose/knife_edge.cpp
  fitmat/diagnose/effects/detection_threshold.cpp
  fitmat/diagnose/effects/saturation.cpp
  fitmat/diagnose/effects/angle_offset.cpp
  fitmat/diagnose/effects/holder_tilt.cpp
  fitmat/diagnose/effects/specular_lobe.cpp
  fitmat/diagnose/effects/beam_divergence.cpp
  fitmat/diagnose/effects/subcell_feature.cpp
  fitmat/export/mdl_writer.cpp
  fitmat/engine/cpu/cpu_engine.cpp
  fitmat/engine/vulkan/context.cpp
  fitmat/engine/vulkan/shaders.cpp
  fitmat/engine/vulkan/vulkan_engine.cpp
)

# The CPU kernels, compiled twice: threaded and vectorised, and the plain scalar
# single-thread baseline that `fitmat bench` measures against.
add_library(fitmat_kernel_simd OBJECT fitmat/engine/cpu/cpu_kernels.cpp)
# One parameter set per vector lane: 16 where the machine has AVX-512 (cpu_kernels.cpp).
target_compile_definitions(fitmat_kernel_simd PRIVATE FITMAT_KERNEL_NS=simd FITMAT_KERNEL_THREADS=1 FITMAT_KERNEL_WIDE=1)
target_compile_options(fitmat_kernel_simd PRIVATE -O3 -ffast-math
  $<$<BOOL:${FITMAT_NATIVE}>:-march=native -mprefer-vector-width=512>)
target_link_libraries(fitmat_kernel_simd PRIVATE OpenMP::OpenMP_CXX)
# clang (the sanitizer builds) reports each `omp simd` loop it leaves scalar; GCC's
# -fopt-info-vec is where the vectorisation is checked.
target_compile_options(fitmat_kernel_simd PRIVATE $<$<CXX_COMPILER_ID:Clang>:-Wno-pass-failed>)
add_library(fitmat_kernel_scalar OBJECT fitmat/engine/cpu/cpu_kernels.cpp)
target_compile_definitions(fitmat_kernel_scalar PRIVATE FITMAT_KERNEL_NS=scalar)
# The same instruction set as the simd build (FMA, where the machine has it), so that
# the ratio measures vectorisation and threads, not the ISA.
target_compile_options(fitmat_kernel_scalar PRIVATE -O2 -fno-tree-vectorize
  $<$<BOOL:${FITMAT_NATIVE}>:-march=native>)
foreach(k fitmat_kernel_simd fitmat_kernel_scalar)
  target_include_directories(${k} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${FITMAT_GENERATED_INCLUDE} ${PROJECT_SOURCE_DIR}/shaders)
  target_link_libraries(${k} PRIVATE nlohmann_json::nlohmann_json glm::glm fitmat_warnings)
endforeach()
target_sources(fitmat_core PRIVATE $<TARGET_OBJECTS:fitmat_kernel_simd> $<TARGET_OBJECTS:fitmat_kernel_scalar>)
# The per-hit evaluation's CPU path is vectorised over hits like the kernels (without
# -ffast-math: it tests its inputs for NaN and infinity).
set_source_files_properties(fitmat/simulate/evaluate_hits.cpp PROPERTIES COMPILE_OPTIONS
  "-fno-trapping-math;-fno-math-errno;-ffp-contract=off;$<$<BOOL:${FITMAT_NATIVE}>:-march=native;-mprefer-vector-width=256>")
# The rays' hits (ray_hits.cpp) and the cpu engine's per-sub-ray terms are vectorised over
# the rays, with the scalar code's IEEE operations (no contraction, no fast-math): a new
# geometry's layout and trace are a diagnosis's largest costs.
set_source_files_properties(fitmat/engine/ray_hits.cpp fitmat/engine/cpu/cpu_engine.cpp PROPERTIES COMPILE_OPTIONS
  "-fno-trapping-math;-fno-math-errno;-ffp-contract=off;$<$<BOOL:${FITMAT_NATIVE}>:-march=native;-mprefer-vector-width=256>")
# The Vulkan engine's copy of the grids out of the device's layout transposes them in AVX
# registers where the machine has them (fitmat/engine/lanes.h).
set_source_files_properties(fitmat/engine/vulkan/vulkan_engine.cpp PROPERTIES COMPILE_OPTIONS
  "$<$<BOOL:${FITMAT_NATIVE}>:-march=native;-mprefer-vector-width=256>")
fitmat_embed_shaders(TARGET fitmat_core SOURCES trace.comp beams.comp grid.comp evaluate.comp)
add_library(fitmat::core ALIAS fitmat_core)
set_target_properties(fitmat_core PROPERTIES OUTPUT_NAME fitmat_core EXPORT_NAME core)
target_include_directories(fitmat_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<BUILD_INTERFACE:${FITMAT_GENERATED_INCLUDE}>
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/shaders>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(fitmat_core
  PUBLIC nlohmann_json::nlohmann_json glm::glm Vulkan::Vulkan
  PRIVATE NLopt::nlopt OpenSSL::Crypto fitmat_warnings opencv_core opencv_imgproc opencv_imgcodecs opencv_photo OpenImageIO::OpenImageIO OpenMP::OpenMP_CXX)

install(TARGETS fitmat_core fitmat_warnings EXPORT fitmatTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/fitmat/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/fitmat
  FILES_MATCHING PATTERN "*.h")
install(FILES ${FITMAT_GENERATED_INCLUDE}/fitmat_version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
# The GLSL/C++ shared kernel headers that fitmat/engine/kernel.h includes.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/shaders/fm DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
