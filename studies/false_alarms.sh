#!/usr/bin/env bash
# How often does the diagnosis report something on scans without a hidden effect (anything
# beyond the detection threshold every LiDAR has, or a non-empty `unexplained`)? Synthesizes
# SEEDS scans of each material that one base family describes (no effect but synth's own
# threshold), diagnoses each at 16 x 16, and prints per scan what was named and which
# covariates were unexplained, then the rates; OUT_DIR/false_alarms.json holds them. JOBS
# scans run at once, one OpenMP thread each (scripts/test.sh says why).
#   studies/false_alarms.sh [SEEDS_PER_MATERIAL] [OUT_DIR] [FIRST_SEED] [JOBS]
# FITMAT=PATH runs another fitmat; by default a private copy of this tree's build
# (studies/preamble.sh says why).
source "$(dirname "$0")/preamble.sh"
seeds=${1:-5}
out=${2:-out/false_alarms}
first=${3:-1001}
jobs=${4:-2}
export OUT=$out
mkdir -p "$out"
for m in white_paint black_paint silica_black astroquartz; do
  for s in $(seq 0 $((seeds - 1))); do echo "$m $((first + s))"; done
done | OMP_NUM_THREADS=1 xargs -P "$jobs" -L 1 sh -c '
  d="$OUT/${0}_$1"
  "$F" synth "$d" --material "$0" --seed "$1" >/dev/null && "$F" diagnose "$d" --json "$d.json" >/dev/null 2>&1
  rm -rf "$d"'
python3 - "$out" <<'PY'
import glob, json, sys
sys.path.insert(0, "studies")
import common
rows = sorted(r for r in glob.glob(sys.argv[1] + "/*_[0-9]*.json") if not r.endswith(".truth.json"))
named = unexplained = 0
scans = []
for r in rows:
    d = json.load(open(r))
    extra = [f["effect"] for f in d["findings"] if f["effect"] != "detection_threshold"]
    cov = [u["covariate"] for u in d["unexplained"]]
    named += bool(extra)
    unexplained += bool(cov)
    scans.append({"scan": r.split('/')[-1][:-5], "named": extra, "unexplained": cov})
    print(f"{r.split('/')[-1][:-5]:28s} named: {','.join(extra) or '-':24s} unexplained: {','.join(cov) or '-'}")
n = len(rows)
common.write_json(sys.argv[1] + "/false_alarms.json", {
    "summary": {"generator": "fitmat synth (library materials, nothing hidden but synth's threshold)", "grid": 16,
                "scans": n, "named_beyond_threshold": named, "unexplained": unexplained}, "scans": scans})
if n:
    print(f"{n} scans: {n - named} ({100 * (n - named) / n:.0f}%) name nothing beyond the threshold, "
          f"{n - unexplained} ({100 * (n - unexplained) / n:.0f}%) have no unexplained covariate")
PY
