# fitmat_embed_shaders(TARGET name SOURCES a.comp b.comp ...)
# Compiles each GLSL compute shader to SPIR-V (Vulkan 1.1) into the build folder, as a
# header with a uint32_t array fitmat_spv_<stem>, and adds its folder to TARGET's
# include path. Include dependencies come from glslangValidator's depfile.
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)

function(fitmat_embed_shaders)
  cmake_parse_arguments(ARG "" "TARGET" "SOURCES" ${ARGN})
  set(out_dir ${CMAKE_BINARY_DIR}/shaders)
  # glslangValidator 12 exits 0 when it cannot write its output: create the folder first.
  file(MAKE_DIRECTORY ${out_dir})
  set(outputs)
  foreach(src ${ARG_SOURCES})
    get_filename_component(stem ${src} NAME_WE)
    set(header ${out_dir}/${stem}.spv.h)
    add_custom_command(
      OUTPUT ${header}
      COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.1 -I${PROJECT_SOURCE_DIR}/shaders
              --vn fitmat_spv_${stem} --depfile ${header}.d -o ${header} ${PROJECT_SOURCE_DIR}/shaders/${src}
      DEPENDS ${PROJECT_SOURCE_DIR}/shaders/${src}
      DEPFILE ${header}.d
      COMMENT "Compiling shader ${src}"
      VERBATIM)
    list(APPEND outputs ${header})
  endforeach()
  add_custom_target(${ARG_TARGET}_shaders DEPENDS ${outputs})
  add_dependencies(${ARG_TARGET} ${ARG_TARGET}_shaders)
  target_include_directories(${ARG_TARGET} PRIVATE ${out_dir})
endfunction()
