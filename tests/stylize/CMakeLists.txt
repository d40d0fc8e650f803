add_executable(test_stylize ../engine/device_fixture.cpp test_stylize.cpp)
target_link_libraries(test_stylize PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_stylize PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
gtest_discover_tests(test_stylize PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)

# Failure regimes: each method driven to where it fails, detected and reported.
add_executable(test_failure_regimes ../engine/device_fixture.cpp test_failure_regimes.cpp)
target_link_libraries(test_failure_regimes PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_failure_regimes PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
gtest_discover_tests(test_failure_regimes PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)
