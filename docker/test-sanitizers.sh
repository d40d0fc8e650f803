#!/usr/bin/env bash
# CI hook (issue 8 items 4-5): the test suite under AddressSanitizer +
# UndefinedBehaviorSanitizer (clang), the fuzz corpora replayed (ctest label
# fuzz), then a bounded libFuzzer run of every target.
#   bash docker/test-sanitizers.sh            # build-fuzz/, 60 s per fuzz target
#   VOLSTYLE_FUZZ_SECONDS=3600 bash docker/test-sanitizers.sh   # the longer run
# The soak (label soak) is left out: under ASan it is slow and tests the spool,
# not memory safety; VOLSTYLE_SANITIZER_CTEST_ARGS overrides the selection.
# Findings fail the script: UBSan does not recover, ASan aborts, LeakSanitizer
# reports leaks (third-party suppressions: tests/sanitizers/*.supp).
set -euo pipefail
cd "$(dirname "$0")/.."
bash docker/install-deps.sh
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j"$(nproc)"
# shellcheck disable=SC2086  # the argument list is meant to split
ctest --preset fuzz -j"$(nproc)" --timeout 1800 ${VOLSTYLE_SANITIZER_CTEST_ARGS:--LE soak}
bash tests/fuzz/run_fuzzers.sh "${VOLSTYLE_FUZZ_SECONDS:-60}" build-fuzz
