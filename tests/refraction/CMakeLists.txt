# Issue 7 item 4: refraction (curved camera rays).
#  test_refraction_paths  (twin only): constant n = straight march; linear index
#                         vs the closed-form ray, Euler order. ~2 s each.
#  test_refraction_device (device + twin): dot-product tests on curved rays,
#                         device vs twin, straight vs constant n. ~15 s.
#  test_refraction_job    (own executable) spec -> run with an `ior` grid (render + stylize), loader and spec errors, spool round trip. ~45 s in all (CLI runs).
add_executable(test_refraction
  ${CMAKE_SOURCE_DIR}/tests/engine/device_fixture.cpp
  ${CMAKE_SOURCE_DIR}/tests/engine/dot_product_check.cpp
  test_refraction_paths.cpp
  test_refraction_device.cpp
)
target_include_directories(test_refraction PRIVATE ${CMAKE_SOURCE_DIR}/tests/engine)
target_link_libraries(test_refraction PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_refraction PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
gtest_discover_tests(test_refraction PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)

add_executable(test_refraction_job test_refraction_job.cpp)
target_link_libraries(test_refraction_job PRIVATE volstyle_jobs volstyle_engine GTest::gtest_main)
target_compile_definitions(test_refraction_job PRIVATE VOLSTYLE_CLI="$<TARGET_FILE:volstyle>")
add_dependencies(test_refraction_job volstyle)
gtest_discover_tests(test_refraction_job DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
