# Frame sequences (jobs/farm/frames, jobs/farm/frame_jobs) and GPU selection on farm
# nodes (engine/vk/device_selection).
#   test_frames            pure: frame ranges, patterns, frame jobs in the spec layer   (< 1 s)
#   test_device_selection  the policy over fake NVIDIA devices, plus one real
#                          selection on this machine's lavapipe                          (~1 s)
#   test_frames_cli        the volstyle binary: sequence example, run --frame, devices  (label frames_cli;
#                          stylizes 3 frames on lavapipe, about a minute on 2 cores)
add_executable(test_frames test_frame_range.cpp test_frame_spec.cpp)
target_link_libraries(test_frames PRIVATE volstyle_jobs GTest::gtest_main)
gtest_discover_tests(test_frames DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 60 LABELS frames)

add_executable(test_device_selection test_device_selection.cpp)
target_link_libraries(test_device_selection PRIVATE volstyle_engine GTest::gtest_main)
gtest_discover_tests(test_device_selection DISCOVERY_TIMEOUT 30
  PROPERTIES ENVIRONMENT "VOLSTYLE_VALIDATION=1" TIMEOUT 120 LABELS frames)

add_executable(test_frames_cli test_frames_cli.cpp)
target_link_libraries(test_frames_cli PRIVATE nlohmann_json::nlohmann_json fmt::fmt GTest::gtest_main)
target_compile_definitions(test_frames_cli PRIVATE VOLSTYLE_CLI="$<TARGET_FILE:volstyle>" VOLSTYLE_REPO="${CMAKE_SOURCE_DIR}")
add_dependencies(test_frames_cli volstyle)
gtest_discover_tests(test_frames_cli DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 600 LABELS "frames;frames_cli")
