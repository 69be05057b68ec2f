#!/usr/bin/env bash
# Do corrected materials transfer (issue 6)? For each hidden effect: a scan A of white paint
# carrying it, and a second scan B of the same sample (same seed, so the same texture) with
# the holder turning about the other axis and no effect. A material is fitted on A with the
# diagnosis's corrections (`fitmat fit`) and without (`--no-correct`); each predicts B
# (`fitmat simulate --compare`) under B's own conditions, which include its sensor's
# detection threshold (synth's default, 1300 digits): an experimenter knows the sensor of the
# second scan. Prints the prediction errors side by side.
#   scripts/transfer.sh [OUT_DIR] [GRID]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/transfer}
grid=${2:-16}
F=build/tools/fitmat
mkdir -p "$out"
printf "%-34s %-44s %12s %12s %8s\n" "hidden in scan A" "corrections found" "RMSE corr." "RMSE uncorr." "gain"
seed=40
for effect in none angle_offset=2 holder_tilt=4 detection_threshold=1700 saturation=1850; do
  seed=$((seed + 1))
  d="$out/${effect%%=*}"
  rm -rf "$d" && mkdir -p "$d"
  fx=()
  [ "$effect" != none ] && fx=(--effect "$effect")
  $F synth "$d/A" --material white_paint --seed $seed "${fx[@]}" >/dev/null
  $F synth "$d/B" --material white_paint --seed $seed --horizontal-axis >/dev/null
  $F fit "$d/A" --out "$d/corrected" --grid "$grid" --folds 0 >/dev/null 2>&1
  $F fit "$d/A" --out "$d/uncorrected" --grid "$grid" --folds 0 --no-correct >/dev/null 2>&1
  for m in corrected uncorrected; do
    $F simulate --material "$d/$m" --experiment "$d/B/experiment.json" --out "$d/B_$m" --threshold 1300 --compare "$d/B" --json "$d/$m.json" >/dev/null 2>&1
  done
  python3 - "$d" "$effect" <<'PY'
import json, sys
d, effect = sys.argv[1], sys.argv[2]
c, u = (json.load(open(f"{d}/{m}.json")) for m in ("corrected", "uncorrected"))
keys = ("threshold_digits", "noise_digits", "ceiling_digits", "offset_deg", "tilt_deg")
found = ", ".join(f"{k}={c['corrections'][k]:.4g}" for k in keys if k in c["corrections"]) or "none"
print(f"{effect:34s} {found[:44]:44s} {c['rmse_w']:12.4g} {u['rmse_w']:12.4g} {100 * (1 - c['rmse_w'] / u['rmse_w']):7.1f}%")
PY
done
