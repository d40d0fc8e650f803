#!/usr/bin/env bash
# The README's second command (and CI's): set up, build, run the whole test
# suite on lavapipe with the Khronos validation layer enabled; then the
# engine-free code (spec, spool, worker, frames, Slurm script) under
# ASan+UBSan and a bounded fuzz run of the spec parser (docker/test-sanitizers-ci.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
bash docker/build.sh
(cd build && ctest --output-on-failure -j"$(nproc)" --timeout 900)
bash docker/test-sanitizers-ci.sh
