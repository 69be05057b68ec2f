#!/usr/bin/env python3
"""Diagnoses scans of the measured retro-reflection shapes, with nothing hidden in them or with
one sensor or geometric effect of a drawn strength, and writes what the diagnosis named, with each sensor
and geometry candidate's free-shape test.

    studies/diagnosis_rates.py OUT.json [--grid 8] [--seeds 1] [--only NAME,...] [--fitmat PATH]
                               [--effect NAME:LO:HI[:positive] ...] [--synth "ARGS"]

The scans come from fitmat synth --material measured:NAME: real measured shapes that no
family of the diagnosis shares, under synth's sensor. With --effect, each scan hides NAME with
a strength drawn uniformly from [LO, HI] with a random sign, or positive with :positive (a
ceiling; Python's random, seeded by the scan's seed and shape, so a run repeats); it counts as detected when NAME is named within
three of its own standard errors of the truth, or 0.2 of its unit. --effect may be given more than
once: each scan then hides all of them together (a pair found jointly), and a scan counts as
detected when every one is named so. --synth passes further options
to fitmat synth (a receiver or beam the model does not share: "--beam-profile tophat
--range-report strongest", "--digits-law table", "--max-digits 255"). Any other sensor or
geometry finding is a false alarm, with one exception: synth's sensor has a detection
threshold on every scan (its truth file says where), so a named threshold is a detection; how
far it lies from synth's is recorded, and the summary counts those more than 50 digits off. A lobe or a sub-cell feature belongs to the sample and
is not counted. A hidden ceiling's record holds the share of the scan's returns (all points of all
steps) that it clips, and the summary counts ceilings found by that share. Runs two scans at a time.
"""
import argparse
import concurrent.futures
import json
import os
import random
import shlex
import subprocess
import sys
import tempfile

import common

# What belongs to the sample, not to the sensor or the geometry.
SAMPLE_EFFECTS = {"specular_lobe", "subcell_feature"}
# A named threshold further than this from synth's own is counted as misplaced.
THRESHOLD_MATCH_DIGITS = 50


def ply_intensities(path):
    """The intensity column of a fitmat-scan/1 step (binary little-endian PLY, FORMAT.md)."""
    import numpy as np
    types = {"float": "<f4", "double": "<f8", "uchar": "u1", "ushort": "<u2", "uint": "<u4", "int": "<i4", "short": "<i2"}
    with open(path, "rb") as f:
        props, n = [], 0
        while True:
            line = f.readline().decode("ascii").strip()
            if line.startswith("element vertex"):
                n = int(line.split()[2])
            elif line.startswith("property"):
                _, t, pname = line.split()
                props.append((pname, types[t]))
            elif line == "end_header":
                break
        return np.frombuffer(f.read(), dtype=np.dtype(props), count=n)["intensity"]


def clipped_share(dataset, ceiling):
    """The share of all returns of all steps that read at or above `ceiling` digits."""
    steps = os.path.join(dataset, "steps")
    clipped = total = 0
    for fn in sorted(os.listdir(steps)):
        i = ply_intensities(os.path.join(steps, fn))
        clipped += int((i >= ceiling - 0.5).sum())
        total += i.size
    return clipped / total if total else 0.0


def one(fitmat, name, grid, seed, work, effects, synth_args):
    d = os.path.join(work, "%s_%d" % (name.replace("/", "_").replace(":", "_"), seed))
    extra, hidden = [], []
    for en, lo, hi, positive in effects:
        rng = random.Random("%s/%d/%s" % (name, seed, en))
        sign = 1 if positive else rng.choice((-1, 1))
        hidden.append((en, sign * rng.uniform(lo, hi)))
        extra += ["--effect", "%s=%.4f" % hidden[-1]]
    subprocess.run([fitmat, "synth", d, "--material", name, "--seed", str(seed)] + extra + synth_args, capture_output=True, text=True, check=True)
    p = subprocess.run([fitmat, "diagnose", d, "--grid", str(grid), "--json", d + ".json"], capture_output=True, text=True)
    if p.returncode != 0:
        return {"material": name, "seed": seed, "error": p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "exit %d" % p.returncode}
    r = json.load(open(d + ".json"))
    truth = json.load(open(d + ".truth.json"))
    # How much a hidden ceiling clips: a ceiling above every reading hides nothing.
    ceiling_clips = clipped_share(d, dict(hidden)["saturation"]) if "saturation" in dict(hidden) else None
    named = [f["effect"] for f in r.get("findings", [])]
    false, threshold_error = [], None
    found = {en: False for en, _ in hidden}
    named_as = {}   # per hidden effect named: its first parameter's value and uncertainty
    for f in r.get("findings", []):
        if f["effect"] in SAMPLE_EFFECTS:
            continue
        if f["effect"] in found:
            truth_value = dict(hidden)[f["effect"]]
            # The parameter synth's VALUE set (its truth file names it), not the finding's
            # first key: the JSON orders keys by name (noise_digits before threshold_digits).
            pn = next(iter(truth["effects"][f["effect"]]))
            v, u = f["parameters"][pn], f["uncertainty"][pn]
            named_as[f["effect"]] = {"value": v, "uncertainty": u, "error": v - truth_value}
            found[f["effect"]] = abs(v - truth_value) <= max(3 * u, 0.2)
            if not found[f["effect"]]:
                false.append(f["effect"] + " (misplaced)")
            continue
        if f["effect"] == "detection_threshold":
            threshold_error = f["parameters"]["threshold_digits"] - truth["sensor"]["threshold_digits"]
            continue
        false.append(f["effect"])
    tested = [{"stage": c["stage"], "effect": c["effect"], "gain": c["gain"], "z": c["z"], "free_shape": c["free_shape"]}
              for c in r.get("candidates", []) if "free_shape" in c]
    return {"material": name, "seed": seed, "grid": grid, "hidden": hidden, "found": found, "named_as": named_as,
            "detected": all(found.values()) if hidden else None, "named": named,
            "false": false, "threshold_error_digits": threshold_error, "ceiling_clipped_share": ceiling_clips, "free_shape_tests": tested,
            "seconds": r["timing"]["seconds"] + r["radiometric_constant"]["seconds"]}


def ceiling_bands(recs):
    """Hidden ceilings found, by the share of the scan's returns they clip."""
    bands = [("none", 0, 0), ("up to 0.1 %", 0, 1e-3), ("0.1-1 %", 1e-3, 1e-2), ("over 1 %", 1e-2, 2)]
    out = {}
    for label, lo, hi in bands:
        inside = [r for r in recs if (r["ceiling_clipped_share"] == 0 if hi == 0 else lo < r["ceiling_clipped_share"] <= hi)]
        out[label] = {"scans": len(inside), "detected": sum(r["found"]["saturation"] for r in inside)}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--grid", type=int, default=8)
    ap.add_argument("--seeds", default="1", help="comma-separated synth seeds")
    ap.add_argument("--only", default="", help="comma-separated measured names")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--effect", action="append", default=[], help="NAME:LO:HI[:positive], e.g. angle_offset:0.5:3 (either sign) "
                                                                  "or saturation:2000:3500:positive; repeat to hide several together")
    ap.add_argument("--synth", default="", help="further fitmat synth options, one string")
    common.add_fitmat_option(ap)
    a = ap.parse_args()
    a.fitmat = common.fitmat(a.fitmat)
    todo = a.only.split(",") if a.only else common.measured_names(a.fitmat)
    seeds = [int(s) for s in a.seeds.split(",")]
    effects = []
    for spec in a.effect:
        en, lo, hi, *sign = spec.split(":")
        if sign not in ([], ["positive"]):
            ap.error("--effect: NAME:LO:HI or NAME:LO:HI:positive")
        effects.append((en, float(lo), float(hi), bool(sign)))
    with tempfile.TemporaryDirectory() as work, concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        futs = [pool.submit(one, a.fitmat, n, a.grid, s, work, effects, shlex.split(a.synth)) for s in seeds for n in todo]
        recs = []
        for f in futs:
            r = f.result()
            recs.append(r)
            print("%-55s seed %d  %s" % (r["material"], r["seed"], "error: " + r["error"] if "error" in r else
                  "named %s%s" % (",".join(r["named"]) or "nothing",
                                  "".join("  (hidden %s=%.3f: %s)" % (en, v, "detected" if r["found"][en] else "MISSED")
                                          for en, v in r["hidden"]))),
                  file=sys.stderr, flush=True)
    ok = [r for r in recs if "error" not in r]
    hidden_words = " and ".join("%s, strength %g-%g %s" % (e[0], e[1], e[2], "positive" if e[3] else "of either sign") for e in effects)
    summary = {"generator": "fitmat synth --material measured:NAME%s (seeds %s), %s" % (
                   " " + a.synth if a.synth else "", a.seeds, "hidden: " + hidden_words if effects else "nothing hidden"), "grid": a.grid,
               "detected": sum(bool(r["detected"]) for r in ok) if effects else None,
               "detected_by_effect": {e[0]: sum(r["found"][e[0]] for r in ok) for e in effects},
               "scans": len(recs), "errors": len(recs) - len(ok), "false_alarm_scans": sum(bool(r["false"]) for r in ok),
               "false_alarms": sum(len(r["false"]) for r in ok),
               "false_alarms_by_effect": {e: sum(e in r["false"] for r in ok) for e in sorted({e for r in ok for e in r["false"]})},
               "thresholds_named": sum(r["threshold_error_digits"] is not None for r in ok),
               "thresholds_misplaced": sum(r["threshold_error_digits"] is not None and
                                           abs(r["threshold_error_digits"]) > THRESHOLD_MATCH_DIGITS for r in ok),
               "ceiling_by_clipped_share": ceiling_bands(ok) if any(e[0] == "saturation" for e in effects) else None,
               "rejected_by_free_shape": sum(not t["free_shape"]["passes"] for r in ok for t in r["free_shape_tests"])}
    common.write_json(a.out, {"summary": summary, "scans": recs})
    print(json.dumps(summary), file=sys.stderr)


if __name__ == "__main__":
    main()
