#!/usr/bin/env bash
# How often does the diagnosis report something on scans without a hidden effect (issues 5
# and 6: nothing beyond the detection threshold every LiDAR has, and an empty `unexplained`,
# in at least 95% of seeds)? Synthesizes SEEDS scans of each material that one base family
# describes (no effect but synth's own threshold), diagnoses each at 16 x 16, and prints per
# scan what was named and which covariates were unexplained, then the rates.
#   scripts/false_alarms.sh [SEEDS_PER_MATERIAL] [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-5}
out=${2:-out/false_alarms}
F=build/tools/fitmat
mkdir -p "$out"
for m in white_paint black_paint silica_black astroquartz; do
  for s in $(seq 1 "$seeds"); do
    seed=$((1000 + s))
    d="$out/${m}_$seed"
    $F synth "$d" --material "$m" --seed "$seed" >/dev/null
    $F diagnose "$d" --json "$d.json" >/dev/null 2>&1
    rm -rf "$d"
  done
done
python3 - "$out" <<'PY'
import glob, json, sys
rows = sorted(glob.glob(sys.argv[1] + "/*_[0-9]*.json"))
rows = [r for r in rows if not r.endswith(".truth.json")]
named = unexplained = 0
for r in rows:
    d = json.load(open(r))
    extra = [f["effect"] for f in d["findings"] if f["effect"] != "detection_threshold"]
    cov = [u["covariate"] for u in d["unexplained"]]
    named += bool(extra)
    unexplained += bool(cov)
    print(f"{r.split('/')[-1][:-5]:28s} named: {','.join(extra) or '-':24s} unexplained: {','.join(cov) or '-'}")
n = len(rows)
print(f"{n} scans: {n - named} ({100 * (n - named) / n:.0f}%) name nothing beyond the threshold, "
      f"{n - unexplained} ({100 * (n - unexplained) / n:.0f}%) have no unexplained covariate")
PY
