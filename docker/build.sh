#!/usr/bin/env bash
# Installs what is missing (Debian 12 packages) and builds volstyle into build/.
# Used by docker/demo.sh, docker/test.sh, .ci/run and the Dockerfile.
# Arguments name the targets to build (docker/demo.sh: just the `volstyle`
# binary); none: everything, tests and benchmarks included.
set -euo pipefail
cd "$(dirname "$0")/.."
bash docker/install-deps.sh
BUILD_TYPE="${VOLSTYLE_BUILD_TYPE:-Release}"
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE="$BUILD_TYPE" >/dev/null
if [ "$#" -gt 0 ]; then
  cmake --build build -j"$(nproc)" --target "$@"
else
  cmake --build build -j"$(nproc)"
fi
