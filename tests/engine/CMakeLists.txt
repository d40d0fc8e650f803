add_executable(test_engine
  device_fixture.cpp
  dot_product_check.cpp
  test_forward_vs_twin.cpp
  test_adjoint.cpp
  test_analytic.cpp
  test_large_volume.cpp
  test_inputs.cpp
  test_fast_paths.cpp
  test_half_storage.cpp
  test_phase.cpp
  test_multiple_scattering.cpp
)
target_link_libraries(test_engine PRIVATE volstyle_engine GTest::gtest_main)
target_include_directories(test_engine PRIVATE ${CMAKE_SOURCE_DIR}/tests/common)
target_compile_definitions(test_engine PRIVATE
  VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}"
  VOLSTYLE_CLI="$<TARGET_FILE:volstyle>")
add_dependencies(test_engine volstyle)
# Every device test runs with the Khronos validation layer and fails on any message.
gtest_discover_tests(test_engine PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)
