#!/usr/bin/env bash
# Installs what is missing, builds, and runs every test (Catch2 under ctest).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
scripts/build.sh
ctest --test-dir build --output-on-failure -j2
