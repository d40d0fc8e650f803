# Report images (contact sheet, turntable, convergence plot): CPU only, no device.
add_executable(test_report
  test_raster.cpp
  test_contact_sheet.cpp
  test_turntable.cpp
  test_convergence_plot.cpp
)
target_link_libraries(test_report PRIVATE volstyle_engine GTest::gtest_main)
gtest_discover_tests(test_report DISCOVERY_TIMEOUT 30)
