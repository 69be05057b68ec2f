#!/usr/bin/env bash
# The main job on the bundled example: install, build, write a synthetic kapton scan,
# and compute its intensity grids (JSON and PNG figures) into out/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
scripts/build.sh
mkdir -p out
build/tools/fitmat synth out/kapton --material kapton --seed 1
build/tools/fitmat grids out/kapton --grid 16 --json out/kapton.grids.json --png out/kapton.grids
echo "fitmat: grids in out/kapton.grids.json, figures in out/kapton.grids/"
