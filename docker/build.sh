#!/usr/bin/env bash
# Installs what is missing (Debian 12 packages) and builds volstyle into build/.
# Used by docker/demo.sh, docker/test.sh, .ci/run and the Dockerfile.
set -euo pipefail
cd "$(dirname "$0")/.."
bash docker/install-deps.sh
BUILD_TYPE="${VOLSTYLE_BUILD_TYPE:-Release}"
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE="$BUILD_TYPE" >/dev/null
cmake --build build -j"$(nproc)"
