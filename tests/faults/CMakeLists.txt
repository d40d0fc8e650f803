# test_faults: device faults through the real `volstyle run` / `serve` with the
# VOLSTYLE_INJECT_FAULT seam (seconds), and the spool soak (3 workers, a few
# hundred tiny jobs, random SIGKILLs; ~2 min by default, label "soak";
# VOLSTYLE_SOAK_JOBS / VOLSTYLE_SOAK_SUBMITTERS / VOLSTYLE_SOAK_KILL_MS scale it).
find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(test_faults test_device_faults.cpp)
target_link_libraries(test_faults PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_faults PRIVATE VOLSTYLE_CLI="$<TARGET_FILE:volstyle>")
add_dependencies(test_faults volstyle)
# Device work runs in the volstyle children; they inherit the validation layer.
gtest_discover_tests(test_faults DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" TIMEOUT 120 LABELS faults)

add_executable(test_soak test_soak.cpp)
target_link_libraries(test_soak PRIVATE volstyle_jobs volstyle_engine GTest::gtest_main Threads::Threads)
target_compile_definitions(test_soak PRIVATE VOLSTYLE_CLI="$<TARGET_FILE:volstyle>")
add_dependencies(test_soak volstyle)
gtest_discover_tests(test_soak DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 LABELS "soak;long")
