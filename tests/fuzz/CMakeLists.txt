# Fuzz targets (issue 8 item 4): the job spec parser + validator, image loading
# (OIIO: EXR/HDR/PNG/TIFF -> readImage, loadTargetImage) and VDB loading.
#
# Every build compiles each target with a replay driver (replay_main.cpp) and
# registers a ctest that runs the committed seed corpus and the regression
# inputs through it (seconds). With -DVOLSTYLE_FUZZ=ON (clang; preset "fuzz")
# the same sources also link against libFuzzer as fuzz_<name>; run them with
# tests/fuzz/run_fuzzers.sh SECONDS.
find_package(OpenImageIO CONFIG REQUIRED)

set(_fuzz_dir ${CMAKE_CURRENT_SOURCE_DIR})
set(_targets spec image vdb)
set(_libs_spec volstyle_jobs)
set(_libs_image volstyle_io)
set(_libs_vdb volstyle_io)

foreach(t IN LISTS _targets)
  add_executable(fuzz_replay_${t} fuzz_${t}.cpp replay_main.cpp)
  target_include_directories(fuzz_replay_${t} PRIVATE ${CMAKE_SOURCE_DIR} ${_fuzz_dir})
  target_link_libraries(fuzz_replay_${t} PRIVATE ${_libs_${t}})
  add_test(NAME fuzz_replay_${t}
           COMMAND fuzz_replay_${t} ${_fuzz_dir}/corpus/${t} ${_fuzz_dir}/regressions/${t})
  set_tests_properties(fuzz_replay_${t} PROPERTIES LABELS fuzz TIMEOUT 120)
  if(VOLSTYLE_FUZZ)
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_include_directories(fuzz_${t} PRIVATE ${CMAKE_SOURCE_DIR} ${_fuzz_dir})
    target_link_libraries(fuzz_${t} PRIVATE ${_libs_${t}})
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  endif()
endforeach()
