#!/usr/bin/env bash
# Installs what is missing, builds, and runs every test: Catch2 and the C API checks under
# ctest, then the Python bindings' pytest suite (Dask batch, pages in headless Chromium)
# in a virtual environment (.venv).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
# The browser the report pages are tested in: Debian's Chromium and its ChromeDriver.
scripts/deps.sh --only chromium chromium-driver
scripts/build.sh
scripts/python.sh
# Two tests at a time, one OpenMP thread each: two tests of two threads on two cores spend
# their time in OpenMP's spin-waits (a diagnosis ran 4x slower beside another than alone;
# one thread each, two at once, is faster than one at a time with both).
OMP_NUM_THREADS=1 ctest --test-dir build --output-on-failure -j2
.venv/bin/python -m pytest -q -p no:cacheprovider bindings/python/tests
# libFuzzer: every harness's corpus and past findings, replayed once under ASan and UBSan
# (clang, build-san/); nothing random, so a change that does not touch the readers cannot
# fail here by chance. Open-ended fuzzing (scripts/sanitize.sh fuzz) and the whole suite under
# the sanitizers (scripts/sanitize.sh test, tsan) are commands of their own: about 35 more
# minutes, outside the test command's budget.
scripts/sanitize.sh replay
