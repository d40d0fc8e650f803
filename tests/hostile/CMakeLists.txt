# test_hostile (issue 8 items 1-3): the hostile corpus through a real
# `volstyle serve`, path confinement, memory estimate vs measurement,
# wall-clock limit, disk full while publishing. Needs the volstyle binary.
add_executable(test_hostile
  hostile_fixture.cpp
  test_confinement.cpp
  test_entry_paths.cpp
  test_hostile_serve.cpp
  test_resource_limits.cpp)
target_link_libraries(test_hostile PRIVATE volstyle_runner GTest::gtest_main)
target_compile_definitions(test_hostile PRIVATE
  VOLSTYLE_CLI="$<TARGET_FILE:volstyle>"
  VOLSTYLE_HOSTILE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
  VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
add_dependencies(test_hostile volstyle)
gtest_discover_tests(test_hostile DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 LABELS hostile)
