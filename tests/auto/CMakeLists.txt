# render.auto (issue 7 item 3): the chooser's pure rules, resampling, the spec's
# pinned fields (test_auto_rules, no device, < 1 s), and the end-to-end claim on
# a held-out real volume (test_auto_end_to_end, lavapipe, ~1-2 min; skips
# without ../shared/data).
add_executable(test_auto_rules test_auto_rules.cpp)
target_link_libraries(test_auto_rules PRIVATE volstyle_engine volstyle_jobs GTest::gtest_main)
gtest_discover_tests(test_auto_rules DISCOVERY_TIMEOUT 60)

add_executable(test_auto_end_to_end ${CMAKE_SOURCE_DIR}/tests/engine/device_fixture.cpp test_auto_end_to_end.cpp)
target_include_directories(test_auto_end_to_end PRIVATE ${CMAKE_SOURCE_DIR}/tests/engine)
target_link_libraries(test_auto_end_to_end PRIVATE volstyle_engine GTest::gtest_main)
target_compile_definitions(test_auto_end_to_end PRIVATE VOLSTYLE_SHARED_DATA="${CMAKE_SOURCE_DIR}/../shared/data")
gtest_discover_tests(test_auto_end_to_end PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" DISCOVERY_TIMEOUT 60)
