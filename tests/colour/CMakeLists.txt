# Colour management, image I/O and painted targets (issue 5): no device needed.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
add_executable(test_colour
  test_colour_config.cpp
  test_image_io.cpp
  test_target_image.cpp
)
target_link_libraries(test_colour PRIVATE volstyle_engine Eigen3::Eigen GTest::gtest_main)
target_compile_definitions(test_colour PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
gtest_discover_tests(test_colour DISCOVERY_TIMEOUT 60)
