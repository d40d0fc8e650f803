#!/usr/bin/env bash
# One deterministic, bounded libFuzzer run of one target, for CI
# (docker/test-sanitizers-ci.sh):
#   tests/fuzz/ci_fuzz.sh TARGET RUNS SECONDS [BUILD_DIR]
# TARGET is spec, image or vdb; BUILD_DIR a preset "fuzz" build (default
# build-fuzz). A fixed seed (1), a fixed run count and a fresh work corpus make
# it the same inputs every time: a finding fails every run until it is fixed,
# never at random. SECONDS only caps a slow machine (a run stopped by it ran
# fewer inputs; the summary says how many). Exploring further, with a corpus
# kept between runs, is tests/fuzz/run_fuzzers.sh.
# Fails (exit 1) on a crash, leak, UBSan report, timeout, out-of-memory or
# contract violation; prints one summary line: executions, coverage, findings.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
target="${1:?usage: ci_fuzz.sh TARGET RUNS SECONDS [BUILD_DIR]}"
runs="${2:?runs}"
seconds="${3:?seconds}"
build="$(cd "${4:-$here/../../build-fuzz}" && pwd)"
bin="$build/tests/fuzz/fuzz_$target"
[[ -x "$bin" ]] || { echo "fuzz_$target: not built in $build (configure with --preset fuzz)"; exit 1; }
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:detect_odr_violation=0:suppressions=$here/../sanitizers/asan.supp}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$here/../sanitizers/lsan.supp:print_suppressions=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1:suppressions=$here/../sanitizers/ubsan.supp}"
# A fresh work corpus: one kept from an earlier run would change what this
# run mutates (and so its inputs); findings of an earlier run were reported then.
work="$build/fuzz-work/ci-$target"; art="$build/fuzz-work/artifacts/ci-$target"; log="$build/fuzz-work/ci-$target.log"
rm -rf "$work" "$art"
mkdir -p "$work" "$art"
dict=(); [[ -f "$here/$target.dict" ]] && dict=(-dict="$here/$target.dict")
# -timeout: one input may take 10 s (a slow input is a finding); -rss_limit_mb
# and -malloc_limit_mb: an input that makes a loader allocate 2 GiB is a finding.
rc=0
"$bin" "$work" "$here/corpus/$target" "$here/regressions/$target" "${dict[@]}" \
  -seed=1 -runs="$runs" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2560 -malloc_limit_mb=2048 \
  -max_len=65536 -artifact_prefix="$art/" -print_final_stats=1 >"$log" 2>&1 || rc=$?
execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | awk '{s+=$2} END {print s+0}')
cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')
findings=$(find "$art" -type f | wc -l)
echo "fuzz_$target: seed 1, $execs of $runs executions, coverage ${cov:-?} edges, $findings finding(s) (log $log)"
if [[ $rc -ne 0 || $findings -ne 0 ]]; then
  find "$art" -type f | sed 's/^/  finding: /'
  grep -m5 -E "ERROR|contract violated|SUMMARY" "$log" | sed 's/^/  /'
  exit 1
fi
