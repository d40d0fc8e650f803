# CPU tests of the least-squares solvers on the double-precision HostSpace.
find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(test_solve test_bounded_lsq.cpp)
target_link_libraries(test_solve PRIVATE volstyle_solve GTest::gtest_main)
gtest_discover_tests(test_solve DISCOVERY_TIMEOUT 30)

add_executable(test_solve_stopping test_stopping_rules.cpp)
target_link_libraries(test_solve_stopping PRIVATE volstyle_solve GTest::gtest_main)
gtest_discover_tests(test_solve_stopping DISCOVERY_TIMEOUT 30)
