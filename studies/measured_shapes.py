#!/usr/bin/env python3
"""Fits every measured retro-reflection shape of data/ (fitmat synth --material measured:NAME)
and writes one JSON record per shape: the chosen base, in-sample and held-out error of the
physical and the single base, clipping, whether the material reproduces its scan, and the scale
of the relative K it was fitted at (1: synth's default).

    studies/measured_shapes.py OUT.json [--grid 8] [--correct] [--only NAME,...] [--fitmat PATH]

The scans come from fitmat synth (its sensor, threshold and noise); the shapes are real
measurements that no model of fitmat's shares. Runs the shapes two at a time.
"""
import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import tempfile

import common



def one(fitmat, name, grid, correct, work, seed):
    d = os.path.join(work, name.replace("/", "_").replace(":", "_"))
    subprocess.run([fitmat, "synth", d, "--material", name, "--seed", str(seed)], capture_output=True, text=True, check=True)
    cmd = [fitmat, "fit", d, "--out", d + ".mat", "--grid", str(grid)] + ([] if correct else ["--no-correct"])
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return {"material": name, "error": p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "exit %d" % p.returncode}
    r = json.load(open(os.path.join(d + ".mat", "fit.json")))
    b = r.get("bases", {})
    rec = {"material": name, "grid": grid, "seed": seed, "corrections": r["corrections"].get("effects", []),
           "base": r["base"], "in_sample_mre": r["metrics"]["in_sample"]["mre"],
           "in_sample_uncorrected_mre": r["metrics"]["in_sample_uncorrected"]["mre"],
           "clipped_share": r["reproduction"]["clipped_share"], "reproduces": r["reproduction"]["reproduces"],
           "step_limit": r["step_limit"], "relative_scale": r["radiometric_constant"]["relative_scale"]}
    for k in ("physical", "single"):
        if k in b:
            rec[k] = {"in_sample_mre": b[k]["in_sample"]["mre"], "clipped_share": b[k]["clipped_share"],
                      "held_out_mre": b[k].get("held_out", {}).get("mre")}
    return rec


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--grid", type=int, default=8)
    ap.add_argument("--correct", action="store_true", help="diagnose first and fit under the corrections it names")
    ap.add_argument("--only", default="", help="comma-separated measured names")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    common.add_fitmat_option(ap)
    a = ap.parse_args()
    a.fitmat = common.fitmat(a.fitmat)
    todo = a.only.split(",") if a.only else common.measured_names(a.fitmat)
    with tempfile.TemporaryDirectory() as work, concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        futs = [pool.submit(one, a.fitmat, n, a.grid, a.correct, work, a.seed) for n in todo]
        recs = []
        for f in futs:
            r = f.result()
            recs.append(r)
            print("%-55s %s" % (r["material"], "error: " + r["error"] if "error" in r else
                  "MRE %.2f%% clip %.4f %s" % (100 * r["in_sample_mre"], r["clipped_share"], "" if r["reproduces"] else "NOT REPRODUCED")),
                  file=sys.stderr, flush=True)
    ok = [r for r in recs if "error" not in r]
    both = [r for r in ok if "physical" in r and "single" in r and r["physical"]["held_out_mre"] is not None and r["single"]["held_out_mre"] is not None]
    summary = {"generator": "fitmat synth --material measured:NAME (seed %d)" % a.seed, "grid": a.grid, "correct": a.correct,
               "shapes": len(recs), "errors": len(recs) - len(ok), "reproduced": sum(r["reproduces"] for r in ok),
               "no_clipped_texel": sum(r["clipped_share"] == 0 for r in ok),
               "relative_k_raised": sum(r["relative_scale"] > 1 for r in ok),
               "physical_beats_single_held_out": sum(r["physical"]["held_out_mre"] < r["single"]["held_out_mre"] for r in both),
               "compared": len(both)}
    common.write_json(a.out, {"summary": summary, "shapes": recs})
    print(json.dumps(summary), file=sys.stderr)


if __name__ == "__main__":
    main()
