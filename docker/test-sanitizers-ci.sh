#!/usr/bin/env bash
# The part of the sanitizer and fuzzing work that fits CI's time budget (called
# by docker/test.sh): the engine-free code (job spec parser and validator,
# spool, worker, frames, the Slurm batch script) and the device-free file code
# (engine/CMakeLists.txt: volstyle_io) built with clang under AddressSanitizer +
# UndefinedBehaviorSanitizer (+ libFuzzer coverage, preset "fuzz"), the unit
# tests of the former run under the sanitizers, then deterministic bounded
# libFuzzer runs (tests/fuzz/ci_fuzz.sh: seed 1, a fixed run count, a fresh work
# corpus, each capped at 120 s) of the spec fuzzer and the image and VDB
# loaders' fuzzers. Measured on this 2-core machine (session 6, one other
# fuzzer beside it): the image run 8000 executions in 22 s, the VDB run 20 000
# in 54 s (7275 edges), no findings; the whole stage from an empty build-fuzz
# without ccache took 467 s (session 5, before the VDB run was added).
# VOLSTYLE_CI_FUZZ_LOADERS=0 leaves the image fuzzer out, VOLSTYLE_CI_FUZZ_VDB=0
# the VDB fuzzer.
# Not here (see docs/TESTING.md "Sanitizers and fuzzing"): the whole suite under the
# sanitizers (clang build of everything ~22 CPU-min, i.e. ~11 min on 2 idle
# cores, plus the suite itself, ~30 min under ASan): docker/test-sanitizers.sh;
# longer fuzzing with a kept corpus: tests/fuzz/run_fuzzers.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
here="$(pwd)"
seconds="${VOLSTYLE_CI_FUZZ_SECONDS:-120}"
# A fixed seed and run count make CI's fuzz run the same inputs every time (a
# finding fails every run until fixed, never at random); VOLSTYLE_CI_FUZZ_RUNS
# and a time cap bound it. Exploring further is docker/test-sanitizers.sh.
runs="${VOLSTYLE_CI_FUZZ_RUNS:-150000}"
image_runs="${VOLSTYLE_CI_FUZZ_IMAGE_RUNS:-8000}"
vdb_runs="${VOLSTYLE_CI_FUZZ_VDB_RUNS:-20000}"
targets=(spec:"$runs")
build_targets=(test_jobs test_frames test_farm_slurm_script fuzz_spec)
# The loaders' fuzzers gate CI: every finding so far is fixed and kept as a
# regression input (tests/fuzz/known_issues/README.md lists what they were).
if [[ "${VOLSTYLE_CI_FUZZ_LOADERS:-1}" == 1 ]]; then
  targets+=(image:"$image_runs")
  build_targets+=(fuzz_image)
fi
if [[ "${VOLSTYLE_CI_FUZZ_VDB:-1}" == 1 ]]; then
  targets+=(vdb:"$vdb_runs")
  build_targets+=(fuzz_vdb)
fi
cmake --preset fuzz >/dev/null
cmake --build build-fuzz -j"$(nproc)" --target "${build_targets[@]}"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:detect_odr_violation=0:suppressions=$here/tests/sanitizers/asan.supp"
export LSAN_OPTIONS="suppressions=$here/tests/sanitizers/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$here/tests/sanitizers/ubsan.supp"
for t in jobs/test_jobs frames/test_frames farm/test_farm_slurm_script; do
  echo "== ASan+UBSan: $t"
  (cd "build-fuzz/tests/$(dirname "$t")" && "./$(basename "$t")" --gtest_brief=1)
done
# Fixed seed, fixed run counts (the same inputs every run), each capped at
# $seconds; tests/fuzz/ci_fuzz.sh fails on a finding.
status=0
for t in "${targets[@]}"; do
  echo "== libFuzzer: fuzz_${t%%:*}, seed 1, ${t#*:} runs (at most ${seconds} s)"
  bash tests/fuzz/ci_fuzz.sh "${t%%:*}" "${t#*:}" "$seconds" build-fuzz || status=1
done
exit $status
