# Cameras from DCCs (issue 5): film backs, the OpenEXR worldToCamera / worldToNDC
# matrices, and the render -> EXR -> camera -> render round trip on the device.
add_executable(test_scene
  ../engine/device_fixture.cpp
  test_filmback.cpp
  test_exr_matrices.cpp
  test_exr_header.cpp
  test_exr_round_trip.cpp
)
target_link_libraries(test_scene PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_scene PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
# Device tests run with the Khronos validation layer and fail on any message.
gtest_discover_tests(test_scene PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)
