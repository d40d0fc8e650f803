#!/usr/bin/env bash
# The README's first command: set up, build, generate the bundled example (a
# procedural cloud and two painted views) and run the stylization job on it,
# on lavapipe unless a GPU is present. Results: out/demo_cloud_stylize/.
set -euo pipefail
cd "$(dirname "$0")/.."
# Only the binary the demo runs: the whole tree (tests, benchmarks) is the
# test command's (docker/test.sh). Measured: 130 of the tree's 247 build steps
# (`ninja -C build -t commands volstyle | wc -l`).
bash docker/build.sh volstyle
./build/cli/volstyle demo --job jobs/examples/stylize_cloud.json
./build/cli/volstyle run jobs/examples/stylize_cloud.json
echo "outputs: $(pwd)/out/demo_cloud_stylize (look at contact_sheet.png first; also convergence.png, turntable.png, volume.vdb, views/, novel/, report.json)"
