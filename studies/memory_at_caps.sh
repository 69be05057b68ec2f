#!/usr/bin/env bash
# Peak memory of each command near the input caps (docs/limits.md). Synthesizes a
# scan of STEPS steps, grows every step's cloud to POINTS points (the scan's own returns,
# repeated with a jitter well inside a grid cell, so every point is kept), then runs grids,
# fit, fit with its diagnosis, and diagnose on it under /usr/bin/time -v and prints each one's
# peak resident memory, wall time and exit status (OUT_DIR/memory_at_caps.json). The defaults are the caps: 4 steps of
# 50,000,000 points, 200,000,000 kept points in all (2.8 GB of PLY under OUT).
#   studies/memory_at_caps.sh [OUT_DIR] [STEPS] [POINTS]
# FITMAT=PATH runs another fitmat; by default a private copy of this tree's build
# (studies/preamble.sh says why).
source "$(dirname "$0")/preamble.sh"
out=${1:-out/memory_at_caps}
steps=${2:-4}
points=${3:-50000000}
[ -x /usr/bin/time ] || { echo "memory_at_caps: needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
rm -rf "$out"
mkdir -p "$out"
"$F" synth "$out/scan" --steps "$steps" --subrays 4 --seed 7 >/dev/null
python3 - "$out/scan" "$points" <<'PY'
import json, struct, sys
from pathlib import Path
import random

scan, points = Path(sys.argv[1]), int(sys.argv[2])
exp = json.loads((scan / "experiment.json").read_text())
for step in exp["steps"]:
    ply = scan / step["cloud"]
    raw = ply.read_bytes()
    body = raw[raw.index(b"end_header\n") + 11:]
    rec = 14  # float x, y, z and ushort intensity, as synth writes
    n = len(body) // rec
    assert n > 0, f"{ply}: no points"
    # The returns jittered by under 0.1 mm (a grid cell is 5 mm at 16 x 16): they stay in
    # the ROI and in their windows, so the reader keeps all of them.
    rng = random.Random(7)
    shifted = []
    for k in range(16):
        dx, dy = rng.uniform(-1e-4, 1e-4), rng.uniform(-1e-4, 1e-4)
        block = bytearray(body[: n * rec])
        for i in range(n):
            x, y, z = struct.unpack_from("<fff", block, i * rec)
            struct.pack_into("<fff", block, i * rec, x + dx, y + dy, z)
        shifted.append(bytes(block))
    header = raw[: raw.index(b"end_header\n") + 11].decode()
    header = header.replace(f"element vertex {n}\n", f"element vertex {points}\n")
    with open(ply, "wb") as f:
        f.write(header.encode())
        written = 0
        while written < points:
            for block in shifted:
                take = min(n, points - written)
                f.write(block[: take * rec])
                written += take
                if written == points:
                    break
    print(f"memory_at_caps: {ply.name}: {points} points ({ply.stat().st_size / 1e6:.0f} MB)")
PY
measure() {
  local name=$1
  shift
  local rc=0
  /usr/bin/time -v -o "$out/$name.time" "$F" "$@" >"$out/$name.out" 2>"$out/$name.err" || rc=$?
  local rss wall
  rss=$(awk -F': ' '/Maximum resident set size/ {printf "%.2f", $2 / 1e6}' "$out/$name.time")   # kB to GB
  wall=$(awk -F': ' '/Elapsed \(wall clock\)/ {print $2}' "$out/$name.time")
  printf '%-22s peak %6s GB  wall %8s  exit %d\n' "$name" "$rss" "$wall" "$rc"
  printf '{"command": "%s", "peak_gb": %s, "wall": "%s", "exit": %d}\n' "$name" "$rss" "$wall" "$rc" >> "$out/rows.jsonl"
}
echo "memory_at_caps: $steps steps x $points points on $(nproc) cores, $(awk '/MemTotal/ {printf "%.0f GB", $2 / 1048576}' /proc/meminfo)"
measure grids grids "$out/scan" --grid 64 --json "$out/grids.json" --quiet
measure fit_no_correct fit "$out/scan" --grid 16 --folds 0 --no-correct --backend cpu --out "$out/material"
measure fit fit "$out/scan" --grid 16 --folds 2 --backend cpu --out "$out/material_corrected"
measure diagnose diagnose "$out/scan" --grid 16 --folds 2 --backend cpu --json "$out/diagnosis.json"
python3 - "$out" "$steps" "$points" <<'PY'
import json, sys
sys.path.insert(0, "studies")
import common
out, steps, points = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rows = [json.loads(l) for l in open(out + "/rows.jsonl")]
common.write_json(out + "/memory_at_caps.json", {"generator": "fitmat synth, every cloud grown to the points given",
                                                  "steps": steps, "points_per_step": points, "rows": rows})
PY
