# Benchmarks: built with the project, never run by ctest (machines are shared
# and noisy; benchmarks print figures and ratios measured in the same run).
add_executable(volstyle_bench bench_solver.cpp)
target_link_libraries(volstyle_bench PRIVATE volstyle_engine CLI11::CLI11)
target_compile_definitions(volstyle_bench PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
add_executable(volstyle_bench_kernels bench_kernels.cpp)
target_link_libraries(volstyle_bench_kernels PRIVATE volstyle_engine CLI11::CLI11)
target_compile_definitions(volstyle_bench_kernels PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
# The speed-vs-accuracy chart (issue 7 item 5): CSV + PNG; see bench_accuracy.cpp.
add_executable(volstyle_bench_accuracy bench_accuracy.cpp)
target_link_libraries(volstyle_bench_accuracy PRIVATE volstyle_engine CLI11::CLI11)
target_compile_definitions(volstyle_bench_accuracy PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
# fp32 vs fp16 storage (issue 7 item 2): W, Wᵀ, render time ratios, bytes and error.
add_executable(volstyle_bench_precision bench_precision.cpp)
target_link_libraries(volstyle_bench_precision PRIVATE volstyle_engine CLI11::CLI11)
target_compile_definitions(volstyle_bench_precision PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
# The cost of refraction (issue 7 item 4): curved vs straight rays, same run.
add_executable(volstyle_bench_refraction bench_refraction.cpp)
target_link_libraries(volstyle_bench_refraction PRIVATE volstyle_engine CLI11::CLI11)
# Regularisation weights on consistent recovery problems (data-relative vs absolute).
add_executable(volstyle_bench_regularization bench_regularization.cpp)
target_link_libraries(volstyle_bench_regularization PRIVATE volstyle_engine CLI11::CLI11)
target_compile_definitions(volstyle_bench_regularization PRIVATE VOLSTYLE_TEST_DATA="${VOLSTYLE_TEST_DATA_DIR}")
# Duplicate-key detection on large specs: the SAX pass against the callback DOM parser it replaced.
add_executable(volstyle_bench_spec_parse bench_spec_parse.cpp)
target_link_libraries(volstyle_bench_spec_parse PRIVATE volstyle_jobs CLI11::CLI11)
