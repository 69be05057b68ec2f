#!/usr/bin/env bash
# Do corrected materials transfer? For each hidden effect: a scan A of white paint
# carrying it, and a second scan B of the same sample (same seed, so the same texture) with
# the holder turning about the other axis and no effect. A material is fitted on A with the
# diagnosis's corrections (`fitmat fit`) and without (`--no-correct`); each predicts B
# (`fitmat simulate --compare`) under B's own conditions, which include its sensor's
# detection threshold (synth's default, 1300 digits): an experimenter knows the sensor of the
# second scan. Prints the prediction errors side by side; OUT_DIR/<effect>/row.json holds each.
# Rows are MATERIAL:EFFECT (EFFECT none, or NAME=VALUE) with their seed; beam_divergence is
# hidden in kapton netting, the one library material with structure at the cells' spacing
# (docs/limits.md).
#   studies/transfer.sh [OUT_DIR] [GRID] [ROW...]   (rows by their effect name; default all)
# FITMAT=PATH runs another fitmat; by default a private copy of this tree's build
# (studies/preamble.sh says why).
source "$(dirname "$0")/preamble.sh"
out=${1:-out/transfer}
grid=${2:-16}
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
sys.path.insert(0, "studies")
import common
d, effect = sys.argv[1], sys.argv[2]
c, u = (json.load(open(f"{d}/{m}.json")) for m in ("corrected", "uncorrected"))
keys = ("threshold_digits", "noise_digits", "ceiling_digits", "offset_deg", "tilt_deg", "divergence_mrad", "measured_divergence_mrad")
found = ", ".join(f"{k}={c['corrections'][k]:.4g}" for k in keys if k in c["corrections"]) or "none"
print(f"{effect:34s} {found[:44]:44s} {c['rmse_w']:12.4g} {u['rmse_w']:12.4g} {100 * (1 - c['rmse_w'] / u['rmse_w']):7.1f}%")
common.write_json(f"{d}/row.json", {"generator": "fitmat synth, scan A with the effect, scan B about the other axis",
                                    "hidden": effect, "corrections": c["corrections"], "rmse_w_corrected": c["rmse_w"],
                                    "rmse_w_uncorrected": u["rmse_w"], "gain": 1 - c["rmse_w"] / u["rmse_w"]})
PY
done
