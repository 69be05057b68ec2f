#!/usr/bin/env bash
# The knife edge's sweeps (docs/method.md, the beam on the plate's edges): synthesizes one scan per material and hidden-effect set, runs `fitmat diagnose --effects
# beam_divergence` on it (the baseline and the edge measurement only), and prints each scan's
# measured beam, its 95% interval and whether it was named wider (OUT_DIR/beam_sweep.json). JOBS scans run at once,
# one OpenMP thread each (scripts/test.sh says why).
#   studies/beam_sweep.sh [OUT_DIR] [SEED] [JOBS] [SET ...]
# A SET is a comma-separated list of synth effects, 'none' for none; the default sets are
# none, beam_divergence=8 and beam_divergence=3, on every library material. MATERIALS (space
# separated) restricts the materials, e.g. a beam beside a sensor effect:
#   MATERIALS=white_paint studies/beam_sweep.sh out/pairs 40 2 \
#       beam_divergence=8,detection_threshold=1700 beam_divergence=8,saturation=1850
# FITMAT=PATH runs another fitmat; by default a private copy of this tree's build
# (studies/preamble.sh says why).
source "$(dirname "$0")/preamble.sh"
out=${1:-out/beam_sweep}
seed=${2:-100}
jobs=${3:-2}
shift $(($# < 3 ? $# : 3))
sets=("$@")
[ ${#sets[@]} -gt 0 ] || sets=(none beam_divergence=8 beam_divergence=3)
export OUT=$out SEED=$seed
materials=${MATERIALS:-$("$F" synth --list | sed -n '/^Materials:/,/^Effects/p' | sed -n 's/^ *\([a-z_]*\):.*/\1/p')}
mkdir -p "$out"
for m in $materials; do
  for s in "${sets[@]}"; do echo "$m $s"; done
done | OMP_NUM_THREADS=1 xargs -P "$jobs" -L 1 sh -c '
  d="$OUT/${0}_${1}"
  effects=""
  [ "$1" = none ] || for e in $(echo "$1" | tr , " "); do effects="$effects --effect $e"; done
  "$F" synth "$d" --material "$0" --seed "$SEED" $effects >/dev/null && "$F" diagnose "$d" --effects beam_divergence --json "$d.json" >/dev/null 2>&1
  rm -rf "$d"'
python3 - "$out" <<'PY'
import glob, json, sys
sys.path.insert(0, "studies")
import common
scans = []
for r in sorted(r for r in glob.glob(sys.argv[1] + "/*.json") if not r.endswith(".truth.json") and not r.endswith("/beam_sweep.json")):
    b = json.load(open(r))["beam_width"]
    name = r.split("/")[-1][:-5]
    scans.append({"scan": name, "beam_width": b})
    if b is None or not b["measured"]:
        print(f"{name:60s} not measured: {b['reason'] if b else 'not a candidate'}")
    else:
        lo, hi = b["interval_mrad"]
        print(f"{name:60s} {b['divergence_mrad']:5.2f} mrad [{lo:5.2f}, {hi:5.2f}]  wider: {'yes' if b['wider_than_datasheet'] else 'no'}")
common.write_json(sys.argv[1] + "/beam_sweep.json", {"summary": {"generator": "fitmat synth (library materials)",
                                                                   "candidates": "beam_divergence"}, "scans": scans})
PY
