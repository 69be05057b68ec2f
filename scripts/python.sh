#!/usr/bin/env bash
# The Python bindings in a virtual environment (.venv): an editable install from the
# repository, which finds build/capi/libfitmat.so by itself. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e 'bindings/python[test]'
