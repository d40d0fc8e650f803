# Farm integration (issue 9): Slurm job arrays.
#   test_farm_slurm_script: pure script/array generation + the batch script run
#     by bash with a fake volstyle and scontrol (label farm, ~5 s).
#   test_farm_slurm_cluster: real munged/slurmctld/slurmd on localhost, real
#     `volstyle submit --slurm` (label farm, ~75 s; needs root and the
#     slurm-wlm + munge packages, skipped only when those are absent).
find_package(GTest REQUIRED)
include(GoogleTest)

add_library(volstyle_farm_testing STATIC slurm_cluster.cpp)
target_include_directories(volstyle_farm_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(volstyle_farm_testing PUBLIC volstyle_jobs fmt::fmt)
target_compile_features(volstyle_farm_testing PUBLIC cxx_std_20)

add_executable(test_farm_slurm_script test_slurm_script.cpp)
target_link_libraries(test_farm_slurm_script PRIVATE volstyle_jobs volstyle_farm_testing GTest::gtest GTest::gtest_main)
gtest_discover_tests(test_farm_slurm_script DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 120 LABELS farm)

add_executable(test_farm_slurm_cluster test_slurm_cluster.cpp)
target_link_libraries(test_farm_slurm_cluster PRIVATE volstyle_engine volstyle_farm_testing
                      nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main)
# The tests run the real binary: build it first, pass its path.
add_dependencies(test_farm_slurm_cluster volstyle)
target_compile_definitions(test_farm_slurm_cluster PRIVATE VOLSTYLE_BINARY="$<TARGET_FILE:volstyle>")
# Each test starts its own cluster (own ports, own munge socket), so the two may run in parallel.
gtest_discover_tests(test_farm_slurm_cluster DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 400 LABELS farm)
