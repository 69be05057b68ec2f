#!/usr/bin/env bash
# Installs what is missing, builds, and runs every test: Catch2 and the C API checks under
# ctest, then the Python bindings' pytest suite in a virtual environment (.venv).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
scripts/build.sh
scripts/python.sh
ctest --test-dir build --output-on-failure -j2
.venv/bin/python -m pytest -q bindings/python/tests
