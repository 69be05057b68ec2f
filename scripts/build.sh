#!/usr/bin/env bash
# Configures and builds fitmat into build/ (Release). Safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build
