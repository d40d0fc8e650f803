# test_jobs: schema/parser agreement, the broken-spec corpus, resolved-spec
# round trip, the spool protocol (unit tests), and a multi-process spool test
# with a worker killed by SIGKILL mid-job.
find_package(GTest REQUIRED)
find_package(CLI11 CONFIG REQUIRED)

add_executable(test_jobs
  test_spec.cpp
  test_spec_limits.cpp
  test_spool.cpp
  test_worker.cpp
  test_spool_multiprocess.cpp
  test_cli.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/../../cli/commands_jobs.cpp)
target_include_directories(test_jobs PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../..)
target_compile_definitions(test_jobs PRIVATE
  VOLSTYLE_JOBS_CORPUS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/corpus"
  VOLSTYLE_JOBS_EXAMPLES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../../jobs/examples")
target_link_libraries(test_jobs PRIVATE volstyle_jobs GTest::gtest GTest::gtest_main CLI11::CLI11)

include(GoogleTest)
# One ctest entry per test, run in parallel safely: every test works in its own
# temporary directory.
gtest_discover_tests(test_jobs DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 60 LABELS jobs)
