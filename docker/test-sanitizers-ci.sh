#!/usr/bin/env bash
# The part of the sanitizer and fuzzing work that fits CI's time budget (called
# by docker/test.sh): the engine-free code (job spec parser and validator,
# spool, worker, frames, the Slurm batch script) built with clang under
# AddressSanitizer + UndefinedBehaviorSanitizer (+ libFuzzer coverage, preset
# "fuzz"), its unit tests run under the sanitizers, then a bounded libFuzzer run
# of the spec fuzzer (VOLSTYLE_CI_FUZZ_SECONDS, default 60). ~7 min on 2 cores.
# The whole suite under the sanitizers and the image/VDB fuzzers need the engine
# built with clang as well (far longer): docker/test-sanitizers.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
here="$(pwd)"
seconds="${VOLSTYLE_CI_FUZZ_SECONDS:-120}"
# A fixed seed and run count make CI's fuzz run the same inputs every time (a
# finding fails every run until fixed, never at random); VOLSTYLE_CI_FUZZ_RUNS
# and a time cap bound it. Exploring further is docker/test-sanitizers.sh.
runs="${VOLSTYLE_CI_FUZZ_RUNS:-150000}"
cmake --preset fuzz >/dev/null
cmake --build build-fuzz -j"$(nproc)" --target test_jobs test_frames test_farm_slurm_script fuzz_spec
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:detect_odr_violation=0:suppressions=$here/tests/sanitizers/asan.supp"
export LSAN_OPTIONS="suppressions=$here/tests/sanitizers/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$here/tests/sanitizers/ubsan.supp"
for t in jobs/test_jobs frames/test_frames farm/test_farm_slurm_script; do
  echo "== ASan+UBSan: $t"
  (cd "build-fuzz/tests/$(dirname "$t")" && "./$(basename "$t")" --gtest_brief=1)
done
echo "== libFuzzer: fuzz_spec, seed 1, ${runs} runs (at most ${seconds} s)"
work="build-fuzz/fuzz-work/spec"; art="build-fuzz/fuzz-work/artifacts/spec"
rm -rf "$art"  # findings of an earlier run were reported then; count this run's only
mkdir -p "$work" "$art"
rc=0
build-fuzz/tests/fuzz/fuzz_spec "$work" tests/fuzz/corpus/spec tests/fuzz/regressions/spec -dict=tests/fuzz/spec.dict \
  -seed=1 -runs="$runs" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2560 -malloc_limit_mb=2048 -max_len=65536 \
  -artifact_prefix="$art/" -print_final_stats=1 >build-fuzz/fuzz-work/spec.log 2>&1 || rc=$?
execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' build-fuzz/fuzz-work/spec.log | awk '{s+=$2} END {print s+0}')
cov=$(grep -o 'cov: [0-9]*' build-fuzz/fuzz-work/spec.log | tail -1 | awk '{print $2}')
findings=$(find "$art" -type f | wc -l)
echo "fuzz_spec: seed 1, $execs executions, coverage ${cov:-?} edges, $findings finding(s)"
if [[ $rc -ne 0 || $findings -ne 0 ]]; then
  find "$art" -type f | sed 's/^/  finding: /'
  grep -m5 -E "ERROR|contract violated|SUMMARY" build-fuzz/fuzz-work/spec.log | sed 's/^/  /'
  exit 1
fi
