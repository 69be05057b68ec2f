cmake_minimum_required(VERSION 3.22)
project(fitmat VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "Simulated LiDAR materials fitted to reference scans")

# Options ----------------------------------------------------------------------
option(FITMAT_BUILD_TESTS   "Build the Catch2 test suite"                         ON)
option(FITMAT_BUILD_TOOLS   "Build the fitmat command-line tool"                  ON)
option(FITMAT_NATIVE          "Tune the CPU backend for this machine (-march=native)"  ON)
option(FITMAT_SANITIZE "Build everything with AddressSanitizer and UBSan (scripts/sanitize.sh, build-san/)" OFF)
option(FITMAT_TSAN "Build everything with ThreadSanitizer (scripts/sanitize.sh tsan, build-tsan/)" OFF)
option(FITMAT_FUZZ "Build the libFuzzer harnesses in tests/fuzz (needs clang)" OFF)
option(FITMAT_WARNINGS_AS_ERRORS "Turn compiler warnings into errors (developer builds)" OFF)

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_BINARY_DIR)
  message(FATAL_ERROR "In-tree builds are refused: use cmake -S . -B build")
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)

# No contraction into FMA under clang, as in GCC's ISO mode, so that both compilers' builds
# round the C++ reference alike. (Rays within rounding of a cell edge may still land on
# either side in the shaders and in the C++ trace; the cpu/vulkan test bounds such flips.)
if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  add_compile_options(-ffp-contract=off)
endif()

# Sanitizer and fuzzing builds instrument every target, so they are global flags here.
if(FITMAT_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(FITMAT_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()
if(FITMAT_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "FITMAT_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

# Dependencies (all from Debian's packages; see README) ------------------------
find_package(nlohmann_json 3.10 REQUIRED)
find_package(glm REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs photo)
find_package(OpenImageIO REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(CLI11 REQUIRED)
find_package(NLopt REQUIRED)
find_package(Vulkan REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)   # SHA-256 of batch inputs
list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(FitmatShaders)

# Warnings live on an interface target, never in global flags.
add_library(fitmat_warnings INTERFACE)
target_compile_options(fitmat_warnings INTERFACE
  $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wpedantic -Wshadow -Wno-missing-field-initializers>
  $<$<BOOL:${FITMAT_WARNINGS_AS_ERRORS}>:-Werror>)

add_subdirectory(lib)
add_subdirectory(capi)
if(FITMAT_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(FITMAT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# Install and export, so that find_package(fitmat) works ----------------------
include(CMakePackageConfigHelpers)
install(EXPORT fitmatTargets NAMESPACE fitmat:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fitmat)
configure_package_config_file(cmake/fitmatConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/fitmatConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fitmat)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/fitmatConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/fitmatConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/fitmatConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/fitmat)
