# render.auto (issue 7 item 3): the chooser's pure rules, resampling, the spec's
# pinned fields (test_auto_rules, no device, < 1 s), and the end-to-end claim:
# accuracy met for less counted work, the chooser included, on a development,
# three tuned-on and one held-out case (test_auto_end_to_end, lavapipe,
# 20 s-3 min per case, ~7 min in all on the shared 2-core machine; labels
# "auto;long"; reads tests/data).
add_executable(test_auto_rules test_auto_rules.cpp)
target_link_libraries(test_auto_rules PRIVATE volstyle_engine volstyle_jobs GTest::gtest_main)
gtest_discover_tests(test_auto_rules DISCOVERY_TIMEOUT 60 PROPERTIES LABELS auto)

add_executable(test_auto_end_to_end ${CMAKE_SOURCE_DIR}/tests/engine/device_fixture.cpp test_auto_end_to_end.cpp)
target_include_directories(test_auto_end_to_end PRIVATE ${CMAKE_SOURCE_DIR}/tests/engine)
target_link_libraries(test_auto_end_to_end PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_auto_end_to_end PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
gtest_discover_tests(test_auto_end_to_end DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" TIMEOUT 600 LABELS "auto;long")
