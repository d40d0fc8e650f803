# Issue 7 (accuracy): exact traversal and the convergence of ray marching.
#  test_exact_traversal  (device + twin): Wᵀ = transpose of W for exact traversal,
#                        device vs twin with exact traversal, in-scatter. ~10 s.
#  test_march_convergence (twin only): march error against exact traversal as
#                        steps grow; fitted rates. ~30 s.
#  test_pareto_chart     the chart's Pareto front and drawing. <1 s.
add_executable(test_accuracy
  ${CMAKE_SOURCE_DIR}/tests/engine/device_fixture.cpp
  ${CMAKE_SOURCE_DIR}/tests/engine/dot_product_check.cpp
  test_exact_traversal.cpp
  test_march_convergence.cpp
  test_pareto_chart.cpp
)
target_include_directories(test_accuracy PRIVATE ${CMAKE_SOURCE_DIR}/tests/engine)
target_link_libraries(test_accuracy PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_accuracy PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
gtest_discover_tests(test_accuracy PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)
