#!/usr/bin/env bash
# How often does the diagnosis name a hidden effect of a strength drawn from these
# ranges, and how close does it get?
#   angle_offset         0.5-3 deg, either sign
#   holder_tilt          1-4 deg, either sign
#   detection_threshold  the noise-free median reading at a vanishing angle drawn in 30-80 deg
#   saturation           150-600 digits below the noise-free scan's brightest window mean, on
#                        white paint and astroQuartz (black paint reads under 150 digits above
#                        the sensor's threshold, so such a ceiling would lie below it)
#   specular_lobe        a GGX lobe of weight 0.15-0.5 and roughness 0.05-0.3 on a diffuse paint
# Synthesizes SCANS scans per effect, white and black paint in turn, each strength drawn
# uniformly (Python's random, seeded with FIRST_SEED, so a run can be repeated), diagnoses
# each at 16 x 16, and prints per scan the truth, the fitted value of the effect's trial (the
# one kept, else the last stage's), its gain and z, and whether it was named; then the rate
# per effect and per strength band (OUT_DIR/detection_rates.json). The threshold and the ceiling are drawn from what a
# noise-free scan of each material reads (one per material, written once into OUT_DIR).
# JOBS scans run at once, one OpenMP thread each (scripts/test.sh says why).
#   studies/detection_rates.sh [SCANS_PER_EFFECT] [OUT_DIR] [FIRST_SEED] [JOBS] [EFFECT...]
#   (EFFECT...: only these; default all five)
# FITMAT=PATH runs another fitmat; by default a private copy of this tree's build
# (studies/preamble.sh says why).
source "$(dirname "$0")/preamble.sh"
scans=${1:-6}
out=${2:-out/detection_rates}
first=${3:-3001}
jobs=${4:-2}
only="${*:5}"
export OUT=$out
mkdir -p "$out"
for m in white_paint black_paint astroquartz; do
  [ -f "$out/$m.profile.json" ] && continue
  $F synth "$out/$m.profile" --material "$m" --seed "$first" --no-noise --threshold 0 >/dev/null
  $F grids "$out/$m.profile" --json "$out/$m.profile.tmp" --quiet 2>/dev/null
  mv "$out/$m.profile.tmp" "$out/$m.profile.json"
  rm -rf "$out/$m.profile" "$out/$m.profile.truth.json"
done
python3 - "$scans" "$first" "$out" "$only" <<'PY' | OMP_NUM_THREADS=1 xargs -P "$jobs" -L 1 sh -c '
  d="$OUT/${0}_${1}_$2"; m=$1; s=$2; shift 2
  "$F" synth "$d" --material "$m" --seed "$s" "$@" >/dev/null &&
    "$F" diagnose "$d" --json "$d.json" >/dev/null 2>&1
  rm -rf "$d"'
import json, math, random, statistics, sys
scans, first, out, only = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4].split()
rng = random.Random(first)
sensor = {"scale": 1.0042e-6, "base": 1.00422}   # paper eq. 1; synth's sensor

def digits(p):
    return math.log(p / sensor["scale"]) / math.log(sensor["base"])

def profile(material):
    # Per step: the median window mean, and the brightest window mean of the scan, in digits.
    g = json.load(open(f"{out}/{material}.profile.json"))
    med, top = [], 0.0
    for st in g["steps"]:
        v = [p for row in st["power"] for p in row if p is not None and p > 0]
        med.append(digits(statistics.median(v)) if v else float("nan"))
        top = max([top] + [digits(p) for p in v])
    return med, top

profiles = {m: profile(m) for m in ("white_paint", "black_paint", "astroquartz")}
for effect in ("angle_offset", "holder_tilt", "detection_threshold", "saturation", "specular_lobe"):
    for i in range(scans):
        material = (("white_paint", "astroquartz") if effect == "saturation" else ("white_paint", "black_paint"))[i % 2]
        med, top = profiles[material]
        if effect == "angle_offset":
            args = [f"angle_offset={rng.choice((-1, 1)) * rng.uniform(0.5, 3.0):.2f}"]
        elif effect == "holder_tilt":
            args = [f"holder_tilt={rng.choice((-1, 1)) * rng.uniform(1.0, 4.0):.2f}"]
        elif effect == "detection_threshold":
            args = [f"detection_threshold={med[round(rng.uniform(30, 80))]:.0f}"]
        elif effect == "saturation":
            args = [f"saturation={top - rng.uniform(150, 600):.0f}"]
        else:
            args = [f"specular_lobe={rng.uniform(0.15, 0.5):.3f}", f"specular_lobe.roughness={rng.uniform(0.05, 0.3):.3f}"]
        if only and effect not in only:
            continue
        print(effect, material, first + i, " ".join("--effect " + a for a in args))
PY
python3 - "$out" <<'PY'
import glob, json, sys
sys.path.insert(0, "studies")
import common
# The parameter each effect is judged by, and the edge between its weak and strong bands.
param = {"angle_offset": ("offset_deg", 1.5), "holder_tilt": ("tilt_deg", 2.5), "detection_threshold": ("threshold_digits", None),
         "saturation": ("ceiling_digits", None), "specular_lobe": ("weight", 0.3)}
rates, scans = {}, []
for r in sorted(glob.glob(sys.argv[1] + "/*_[0-9]*.json")):
    if r.endswith(".truth.json") or r.endswith(".profile.json"):
        continue
    effect = next(e for e in param if r.split("/")[-1].startswith(e))
    key, edge = param[effect]
    d = json.load(open(r))
    truth = json.load(open(r[:-5] + ".truth.json"))["effects"][effect]
    # The effect's trial of the last stage that tried it (a threshold is often named first).
    trial = [c for c in d["candidates"] if c["effect"] == effect]
    found = [f for f in d["findings"] if f["effect"] == effect]
    t = max(trial, key=lambda c: (c["kept"], c["stage"])) if trial else None
    fitted = found[0]["parameters"] if found else (t["parameters"] if t else {})
    band = "all" if edge is None else ("weak" if abs(truth[key]) < edge else "strong")
    rates.setdefault((effect, band), []).append(bool(found))
    scans.append({"scan": r.split("/")[-1][:-5], "effect": effect, "truth": truth, "fitted": fitted, "named": bool(found),
                  "gain": t["gain"] if t else None, "z": t["z"] if t else None,
                  "others": [f["effect"] for f in d["findings"] if f["effect"] != effect]})
    shown = "  ".join(f"{k} {truth[k]:7.2f} fitted {fitted.get(k, float('nan')):7.2f}" for k in truth)
    print(f"{r.split('/')[-1][:-5]:32s} {shown}  gain {t['gain'] if t else float('nan'):7.4f} "
          f"z {t['z'] if t else float('nan'):6.2f} named: {'yes' if found else 'no':3s} others: "
          f"{','.join(f['effect'] for f in d['findings'] if f['effect'] != effect) or '-'}")
for (effect, band), hits in sorted(rates.items()):
    key, edge = param[effect]
    where = "" if edge is None else f" {'below' if band == 'weak' else 'from'} {key} {edge}"
    print(f"{effect}{where}: named in {sum(hits)} of {len(hits)}")
common.write_json(sys.argv[1] + "/detection_rates.json", {
    "summary": {"generator": "fitmat synth (white and black paint, astroQuartz for ceilings), one effect hidden", "grid": 16,
                "rates": [{"effect": e, "band": b, "named": sum(h), "scans": len(h)} for (e, b), h in sorted(rates.items())]},
    "scans": scans})
PY
