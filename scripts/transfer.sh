#!/usr/bin/env bash
# Do corrected materials transfer? For each hidden effect: a scan A of white paint
# carrying it, and a second scan B of the same sample (same seed, so the same texture) with
# the holder turning about the other axis and no effect. A material is fitted on A with the
# diagnosis's corrections (`fitmat fit`) and without (`--no-correct`); each predicts B
# (`fitmat simulate --compare`) under B's own conditions, which include its sensor's
# detection threshold (synth's default, 1300 digits): an experimenter knows the sensor of the
# second scan. Prints the prediction errors side by side.
# Rows are MATERIAL:EFFECT (EFFECT none, or NAME=VALUE) with their seed; beam_divergence is
# hidden in kapton netting, the one library material with structure at the cells' spacing
# (README, "fitmat diagnose", limits).
#   scripts/transfer.sh [OUT_DIR] [GRID] [ROW...]   (rows by their effect name; default all)
# FITMAT=PATH runs another build of fitmat; scripts/snapshot.sh makes a copy that keeps
# running while this tree rebuilds (a copy of the binary alone loads this tree's library).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/transfer}
grid=${2:-16}
F=${FITMAT:-build/tools/fitmat}
mkdir -p "$out"
printf "%-34s %-44s %12s %12s %8s\n" "hidden in scan A" "corrections found" "RMSE corr." "RMSE uncorr." "gain"
rows=(41:white_paint:none 42:white_paint:angle_offset=2 43:white_paint:holder_tilt=4 44:white_paint:detection_threshold=1700
      45:white_paint:saturation=1850 5:kapton_netting:beam_divergence=8 43:white_paint:subcell_feature=0.6)
only=("${@:3}")
for row in "${rows[@]}"; do
  IFS=: read -r seed material effect <<<"$row"
  if [ ${#only[@]} -gt 0 ] && [[ ! " ${only[*]} " == *" ${effect%%=*} "* ]]; then continue; fi
  d="$out/${effect%%=*}"
  rm -rf "$d" && mkdir -p "$d"
  fx=()
  [ "$effect" != none ] && fx=(--effect "$effect")
  $F synth "$d/A" --material "$material" --seed $seed "${fx[@]}" >/dev/null
  fb=()
  # A sub-cell feature is the sample's own: scan B carries it too.
  [ "${effect%%=*}" = subcell_feature ] && fb=(--effect "$effect")
  $F synth "$d/B" --material "$material" --seed $seed --horizontal-axis "${fb[@]}" >/dev/null
  $F fit "$d/A" --out "$d/corrected" --grid "$grid" --folds 0 >/dev/null 2>&1
  $F fit "$d/A" --out "$d/uncorrected" --grid "$grid" --folds 0 --no-correct >/dev/null 2>&1
  for m in corrected uncorrected; do
    $F simulate --material "$d/$m" --experiment "$d/B/experiment.json" --out "$d/B_$m" --threshold 1300 --compare "$d/B" --json "$d/$m.json" >/dev/null 2>&1
  done
  python3 - "$d" "$effect" <<'PY'
import json, sys
d, effect = sys.argv[1], sys.argv[2]
c, u = (json.load(open(f"{d}/{m}.json")) for m in ("corrected", "uncorrected"))
keys = ("threshold_digits", "noise_digits", "ceiling_digits", "offset_deg", "tilt_deg", "divergence_mrad", "measured_divergence_mrad")
found = ", ".join(f"{k}={c['corrections'][k]:.4g}" for k in keys if k in c["corrections"]) or "none"
print(f"{effect:34s} {found[:44]:44s} {c['rmse_w']:12.4g} {u['rmse_w']:12.4g} {100 * (1 - c['rmse_w'] / u['rmse_w']):7.1f}%")
PY
done
