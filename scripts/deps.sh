#!/usr/bin/env bash
# Installs what fitmat needs from Debian's packages, only what is missing; safe to rerun.
#   scripts/deps.sh              the build's packages
#   scripts/deps.sh --only P...  only these (the test command's browser, the sanitizer build's clang)
set -euo pipefail
packages=(
  cmake ninja-build g++ pkg-config
  libvulkan-dev mesa-vulkan-drivers vulkan-validationlayers glslang-tools spirv-tools
  libglm-dev libopencv-dev libopenimageio-dev openimageio-tools libimath-dev
  libnlopt-cxx-dev catch2 nlohmann-json3-dev libcli11-dev libssl-dev
  python3-venv
)
if [ "${1:-}" = --only ]; then
  shift
  packages=("$@")
fi
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO=sudo
  echo "fitmat: installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
