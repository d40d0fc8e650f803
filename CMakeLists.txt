cmake_minimum_required(VERSION 3.25)
project(volstyle VERSION 0.1.0 LANGUAGES C CXX)

# volstyle: stylize volumes by solving for emission / albedo / extinction so that
# a single-scattering render matches painted target views (Klehm et al. 2013).
# Every dependency comes from Debian 12 packages: docker/install-deps.sh.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(VOLSTYLE_BUILD_TESTS "Build the test suite" ON)
option(VOLSTYLE_BUILD_BENCHMARKS "Build the benchmarks" ON)

# ccache speeds up rebuilds where it is installed; it is not a dependency (a
# fresh Debian machine, CI and the Docker images build without it).
option(VOLSTYLE_USE_CCACHE "Compile through ccache when it is installed" ON)
if(VOLSTYLE_USE_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  find_program(VOLSTYLE_CCACHE_PROGRAM ccache)
  if(VOLSTYLE_CCACHE_PROGRAM)
    set(CMAKE_C_COMPILER_LAUNCHER ${VOLSTYLE_CCACHE_PROGRAM})
    set(CMAKE_CXX_COMPILER_LAUNCHER ${VOLSTYLE_CCACHE_PROGRAM})
  endif()
endif()

# OpenVDB's package ships its find module under its own cmake folder.
list(APPEND CMAKE_MODULE_PATH /usr/lib/x86_64-linux-gnu/cmake/OpenVDB)

find_package(Vulkan REQUIRED COMPONENTS glslangValidator)
find_package(OpenVDB REQUIRED)
find_package(OpenImageIO CONFIG REQUIRED)
# Debian 12's OpenImageIO package exports /usr/include/opencv4 as an include
# directory although OpenCV is an optional, uninstalled dependency; drop it rather
# than pull in OpenCV's headers.
get_target_property(_oiio_inc OpenImageIO::OpenImageIO INTERFACE_INCLUDE_DIRECTORIES)
list(FILTER _oiio_inc EXCLUDE REGEX "opencv4")
set_target_properties(OpenImageIO::OpenImageIO PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_oiio_inc}")
find_package(OpenColorIO CONFIG REQUIRED PATHS /usr/share/cmake)
# Debian 12 installs OpenColorIO's CMake files in /usr/share/cmake, from which the
# exported target computes the prefix "/" and so the include path "/include";
# point it at the real headers.
set_target_properties(OpenColorIO::OpenColorIO PROPERTIES INTERFACE_INCLUDE_DIRECTORIES /usr/include)
find_package(nlohmann_json REQUIRED)
find_package(valijson CONFIG REQUIRED)
# RE2 (linear-time regular expressions) for the schema's "pattern" keyword:
# valijson's std::regex recurses per input character (jobs/spec/schema_validation.cpp).
find_package(PkgConfig REQUIRED)
pkg_check_modules(RE2 REQUIRED IMPORTED_TARGET re2)
find_package(CLI11 CONFIG REQUIRED)
find_package(spdlog CONFIG REQUIRED)
find_package(fmt CONFIG REQUIRED)
find_package(glm QUIET)
find_package(Threads REQUIRED)

add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers)

# Sanitizer and fuzzing builds (issue 8; presets asan-ubsan and fuzz in
# CMakePresets.json, clang). Every target is instrumented; Debian's libraries are
# not, which ASan and UBSan tolerate. UBSan findings abort (no recovery) so that a
# test with undefined behaviour fails instead of printing and passing. Except the
# alignment check: TBB's concurrent_hash_map (inlined from OpenVDB's headers into
# our code) downcasts its tagged sentinel pointers, and a non-recoverable check
# dies even when suppressed; it stays fatal through UBSAN_OPTIONS=halt_on_error=1
# (the presets and scripts set it), with that one third-party frame suppressed in
# tests/sanitizers/ubsan.supp.
set(VOLSTYLE_SANITIZE "" CACHE STRING "Sanitizers for every target, e.g. address,undefined (clang)")
option(VOLSTYLE_FUZZ "Instrument for libFuzzer and build the tests/fuzz targets (clang)" OFF)
if(VOLSTYLE_SANITIZE)
  add_compile_options(-fsanitize=${VOLSTYLE_SANITIZE} -fno-sanitize-recover=all -fsanitize-recover=alignment
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${VOLSTYLE_SANITIZE})
endif()
if(VOLSTYLE_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

add_subdirectory(shaders)
add_subdirectory(engine)
add_subdirectory(jobs)
add_subdirectory(cli)

if(VOLSTYLE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
