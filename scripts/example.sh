#!/usr/bin/env bash
# The main job on the bundled example: install, build, write a synthetic kapton scan,
# compute its intensity grids (JSON and PNG figures), fit it into an MDL material and
# diagnose it, all into out/; then install the Python bindings into .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
scripts/build.sh
mkdir -p out
build/tools/fitmat synth out/kapton --material kapton --seed 1
build/tools/fitmat grids out/kapton --grid 16 --json out/kapton.grids.json --png out/kapton.grids
build/tools/fitmat fit out/kapton --out out/kapton.material --grid 16
build/tools/fitmat diagnose out/kapton --grid 16 --json out/kapton.diagnosis.json --report out/kapton.diagnosis
scripts/python.sh
echo "fitmat: grids in out/kapton.grids.json, figures in out/kapton.grids/, material in out/kapton.material/, diagnosis in out/kapton.diagnosis/"
