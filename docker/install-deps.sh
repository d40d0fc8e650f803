#!/usr/bin/env bash
# Installs every build, run and test dependency of volstyle from Debian 12
# packages. One script, used by the README's two commands, .ci/run and the
# Dockerfile, so that what CI proves is what a TD and a farm image get.
# Idempotent: skips apt entirely when every package is already installed.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git
  # Vulkan: loader + headers (Vulkan-Hpp RAII ships in libvulkan-dev),
  # Mesa lavapipe (CPU driver), glslang, validation layers, vulkaninfo
  libvulkan-dev mesa-vulkan-drivers glslang-tools vulkan-validationlayers vulkan-tools
  # volumes, images, colour
  libopenvdb-dev libopenvdb-tools libboost-iostreams-dev libopenimageio-dev openimageio-tools libopencolorio-dev
  # reports: text on the contact sheet and plots (FreeType + DejaVu Sans)
  libfreetype-dev fonts-dejavu-core
  # helpers
  libglm-dev nlohmann-json3-dev libvalijson-dev libre2-dev libcli11-dev libspdlog-dev libfmt-dev
  # tests and benchmarks
  libeigen3-dev libgtest-dev libgmock-dev libbenchmark-dev
  # farm integration test: real Slurm daemons on localhost (slurmctld, slurmd, munged)
  slurm-wlm munge
  # fuzzing (libFuzzer) and sanitizer builds
  clang libclang-rt-14-dev
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
