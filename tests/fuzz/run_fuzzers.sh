#!/usr/bin/env bash
# Bounded libFuzzer runs of every fuzz target (issue 8 item 4).
#   tests/fuzz/run_fuzzers.sh SECONDS [BUILD_DIR]
# SECONDS per target (CI: 60; a longer run: 3600 or more). BUILD_DIR is a
# -DVOLSTYLE_FUZZ=ON build (preset "fuzz"; default build-fuzz). Each target
# starts from the committed seeds plus a work corpus kept in
# BUILD_DIR/fuzz-work/<target> (so longer runs resume); crashes, timeouts and
# out-of-memory inputs land in BUILD_DIR/fuzz-work/artifacts/<target>/ and make
# the script fail. Add each one, once fixed, to tests/fuzz/regressions/<target>/.
# Prints one summary line per target: executions, corpus size, findings.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
seconds="${1:?usage: run_fuzzers.sh SECONDS [BUILD_DIR]}"
build="${2:-$here/../../build-fuzz}"
build="$(cd "$build" && pwd)"
jobs="${FUZZ_JOBS:-1}"
status=0
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:suppressions=$here/../sanitizers/asan.supp}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$here/../sanitizers/lsan.supp:print_suppressions=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1:suppressions=$here/../sanitizers/ubsan.supp}"
for target in spec image vdb; do
  bin="$build/tests/fuzz/fuzz_$target"
  if [[ ! -x "$bin" ]]; then echo "fuzz_$target: not built in $build (configure with --preset fuzz)"; status=1; continue; fi
  work="$build/fuzz-work/$target"; art="$build/fuzz-work/artifacts/$target"
  mkdir -p "$work" "$art"
  dict=(); [[ -f "$here/$target.dict" ]] && dict=(-dict="$here/$target.dict")
  log="$build/fuzz-work/$target.log"
  # -timeout: one input may take 10 s (a slow input is a finding); -rss_limit_mb
  # and -malloc_limit_mb: an input that makes a loader allocate 2 GiB is a finding.
  "$bin" "$work" "$here/corpus/$target" "$here/regressions/$target" "${dict[@]}" \
    -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2560 -malloc_limit_mb=2048 -max_len=65536 \
    -jobs="$jobs" -workers="$jobs" -artifact_prefix="$art/" -print_final_stats=1 >"$log" 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | awk '{s+=$2} END {print s+0}')
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')
  findings=$(find "$art" -type f | wc -l)
  echo "fuzz_$target: ${seconds}s, $execs executions, coverage ${cov:-?} edges, corpus $(ls "$work" | wc -l) files, $findings finding(s) (rc $rc, log $log)"
  if [[ $rc -ne 0 || $findings -ne 0 ]]; then status=1; find "$art" -type f | sed 's/^/  finding: /'; grep -m3 -E "ERROR|contract violated|SUMMARY" "$log" | sed 's/^/  /'; fi
done
exit $status
