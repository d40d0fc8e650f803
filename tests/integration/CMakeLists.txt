add_executable(test_end_to_end test_end_to_end.cpp)
target_link_libraries(test_end_to_end PRIVATE volstyle_jobs volstyle_engine GTest::gtest_main)
target_compile_definitions(test_end_to_end PRIVATE VOLSTYLE_CLI="$<TARGET_FILE:volstyle>" VOLSTYLE_REPO="${CMAKE_SOURCE_DIR}")
add_dependencies(test_end_to_end volstyle)
gtest_discover_tests(test_end_to_end DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

add_executable(test_spec_meets_engine test_spec_meets_engine.cpp)
target_link_libraries(test_spec_meets_engine PRIVATE volstyle_runner GTest::gtest_main)
gtest_discover_tests(test_spec_meets_engine DISCOVERY_TIMEOUT 60)
