# VDB in/out against every real file in tests/data and files written here
# with OpenVDB (split vectors, double/half precision, Blender/Houdini grid
# names). No device needed.
add_executable(test_volume
  shared_data.cpp
  test_shared_files.cpp
  test_colour_grids.cpp
  test_vdb_output.cpp
  test_vdb_preflight.cpp
)
target_link_libraries(test_volume PRIVATE volstyle_engine GTest::gtest_main)
target_include_directories(test_volume PRIVATE ${CMAKE_SOURCE_DIR}/tests/common)
target_compile_definitions(test_volume PRIVATE
  VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}"
  VOLSTYLE_VDB_PRINT="/usr/bin/vdb_print")
gtest_discover_tests(test_volume DISCOVERY_TIMEOUT 60)
