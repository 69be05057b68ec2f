#!/usr/bin/env bash
# How often does the diagnosis name a hidden geometric effect of a strength drawn from issue
# 5's ranges (offsets of 0.5-3 deg, tilts of 1-4 deg, either sign)? Synthesizes SCANS scans per
# effect, white and black paint in turn, each strength drawn uniformly (Python's random,
# seeded with FIRST_SEED, so a run can be repeated), diagnoses each at 16 x 16, and prints per
# scan the truth, the fitted value of the effect's trial (the one kept, else the last stage's), its gain and z, and whether it was
# named; then the rate per effect and per strength band. JOBS scans run at once, one OpenMP
# thread each (scripts/test.sh says why).
#   scripts/detection_rates.sh [SCANS_PER_EFFECT] [OUT_DIR] [FIRST_SEED] [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
scans=${1:-6}
out=${2:-out/detection_rates}
first=${3:-3001}
jobs=${4:-2}
export F=build/tools/fitmat OUT=$out
mkdir -p "$out"
python3 - "$scans" "$first" <<'PY' | OMP_NUM_THREADS=1 xargs -P "$jobs" -L 1 sh -c '
  d="$OUT/${0}_${1}_$2"
  "$F" synth "$d" --material "$1" --seed "$2" --effect "$0=$3" >/dev/null && "$F" diagnose "$d" --json "$d.json" >/dev/null 2>&1
  rm -rf "$d"'
import random, sys
scans, first = int(sys.argv[1]), int(sys.argv[2])
rng = random.Random(first)
for effect, lo, hi in (("angle_offset", 0.5, 3.0), ("holder_tilt", 1.0, 4.0)):
    for i in range(scans):
        value = rng.choice((-1, 1)) * rng.uniform(lo, hi)
        print(effect, ("white_paint", "black_paint")[i % 2], first + i, f"{value:.2f}")
PY
python3 - "$out" <<'PY'
import glob, json, sys
param = {"angle_offset": "offset_deg", "holder_tilt": "tilt_deg"}
rates = {}
for r in sorted(glob.glob(sys.argv[1] + "/*_[0-9]*.json")):
    if r.endswith(".truth.json"):
        continue
    effect = next(e for e in param if r.split("/")[-1].startswith(e))
    d = json.load(open(r))
    truth = json.load(open(r[:-5] + ".truth.json"))["effects"][effect][param[effect]]
    # The effect's trial of the last stage that tried it (a threshold is often named first).
    trial = [c for c in d["candidates"] if c["effect"] == effect]
    found = [f for f in d["findings"] if f["effect"] == effect]
    t = max(trial, key=lambda c: (c["kept"], c["stage"])) if trial else None
    fitted = found[0]["parameters"][param[effect]] if found else (t["parameters"][param[effect]] if t else float("nan"))
    band = "weak" if abs(truth) < (1.5 if effect == "angle_offset" else 2.5) else "strong"
    rates.setdefault((effect, band), []).append(bool(found))
    print(f"{r.split('/')[-1][:-5]:32s} truth {truth:6.2f} fitted {fitted:6.2f} gain {t['gain'] if t else float('nan'):7.4f} "
          f"z {t['z'] if t else float('nan'):6.2f} named: {'yes' if found else 'no':3s} others: "
          f"{','.join(f['effect'] for f in d['findings'] if f['effect'] != effect) or '-'}")
for (effect, band), hits in sorted(rates.items()):
    edge = "1.5 deg" if effect == "angle_offset" else "2.5 deg"
    print(f"{effect} {'below' if band == 'weak' else 'from'} {edge}: named in {sum(hits)} of {len(hits)}")
PY
