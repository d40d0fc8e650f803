# Report images (contact sheet, turntable, convergence plot): CPU only, no device.
add_executable(test_report
  test_raster.cpp
  test_contact_sheet.cpp
  test_turntable.cpp
  test_convergence_plot.cpp
)
target_link_libraries(test_report PRIVATE volstyle_engine GTest::gtest_main)
gtest_discover_tests(test_report DISCOVERY_TIMEOUT 30)

# A tool for people, not a test: draws the report images from a finished job's
# output directory (see the comment at the top of report_samples.cpp).
add_executable(report_samples report_samples.cpp)
target_link_libraries(report_samples PRIVATE volstyle_engine nlohmann_json::nlohmann_json)
