#!/usr/bin/env python3
"""Does the physical base transfer better than the paper's single base? For each measured
retro-reflection shape of data/: scan A (fitmat synth --material measured:NAME) hides a
turntable offset of 0.5-3 deg of either sign; scan B is the same sample (same seed, so the
same texture) turning about the other axis, with nothing hidden. A material is fitted on A
with the diagnosis's corrections under each base (`fitmat fit --base physical` and
`--base single`), and each predicts B (`fitmat simulate --compare`) under B's sensor and its
detection threshold, which an experimenter of the second scan knows.

    studies/transfer_bases.py OUT.json [--grid 8] [--seed 1] [--only NAME,...] [--fitmat PATH]

Writes one record per shape (each base's in-sample error on A, its prediction error on B,
the corrections found) and a summary: on how many shapes the physical base predicts B
better, by the mean relative error over B's step limit. Runs two shapes at a time.
"""
import argparse
import concurrent.futures
import json
import os
import random
import subprocess
import sys
import tempfile

import common


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "exit %d" % p.returncode)


def one(fitmat, name, grid, seed, work):
    d = os.path.join(work, name.replace("/", "_").replace(":", "_"))
    rng = random.Random("%s/%d/angle_offset" % (name, seed))
    offset = rng.choice((-1, 1)) * rng.uniform(0.5, 3.0)
    try:
        run([fitmat, "synth", d + "/A", "--material", name, "--seed", str(seed), "--effect", "angle_offset=%.4f" % offset])
        run([fitmat, "synth", d + "/B", "--material", name, "--seed", str(seed), "--horizontal-axis"])
        threshold = json.load(open(d + "/B.truth.json"))["sensor"]["threshold_digits"]
        rec = {"material": name, "seed": seed, "grid": grid, "hidden_offset_deg": offset}
        for base in ("physical", "single"):
            m = "%s/%s.mat" % (d, base)
            run([fitmat, "fit", d + "/A", "--out", m, "--grid", str(grid), "--folds", "0", "--base", base])
            run([fitmat, "simulate", "--material", m, "--experiment", d + "/B/experiment.json", "--out", "%s/B_%s" % (d, base),
                 "--threshold", str(threshold), "--compare", d + "/B", "--json", "%s/%s.json" % (d, base)])
            fit = json.load(open(os.path.join(m, "fit.json")))
            cmp = json.load(open("%s/%s.json" % (d, base)))
            rec[base] = {"base": fit["base"], "corrections": fit["corrections"].get("effects", []),
                         "in_sample_mre_a": fit["metrics"]["in_sample"]["mre"], "predicted_mre_b": cmp["mre"], "predicted_rmse_w_b": cmp["rmse_w"]}
        return rec
    except (RuntimeError, KeyError, OSError, ValueError) as e:
        return {"material": name, "seed": seed, "error": str(e)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--grid", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", default="", help="comma-separated measured names")
    ap.add_argument("--jobs", type=int, default=2)
    common.add_fitmat_option(ap)
    a = ap.parse_args()
    a.fitmat = common.fitmat(a.fitmat)
    todo = a.only.split(",") if a.only else common.measured_names(a.fitmat)
    with tempfile.TemporaryDirectory() as work, concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        recs = []
        for r in pool.map(lambda n: one(a.fitmat, n, a.grid, a.seed, work), todo):
            recs.append(r)
            if "error" in r:
                print("%-55s error: %s" % (r["material"], r["error"]), file=sys.stderr, flush=True)
            else:
                print("%-55s B predicted: physical MRE %6.2f%%  single %6.2f%%" % (
                      r["material"], 100 * r["physical"]["predicted_mre_b"], 100 * r["single"]["predicted_mre_b"]), file=sys.stderr, flush=True)
    ok = [r for r in recs if "error" not in r]
    better = [r for r in ok if r["physical"]["predicted_mre_b"] < r["single"]["predicted_mre_b"]]
    med = lambda xs: sorted(xs)[len(xs) // 2] if xs else None
    summary = {"generator": "fitmat synth --material measured:NAME (seed %d): scan A with a turntable offset of 0.5-3 deg, "
                            "scan B about the horizontal axis with nothing hidden" % a.seed,
               "grid": a.grid, "shapes": len(recs), "errors": len(recs) - len(ok),
               "physical_predicts_b_better": len(better), "compared": len(ok),
               "median_predicted_mre_b": {b: med([r[b]["predicted_mre_b"] for r in ok]) for b in ("physical", "single")}}
    common.write_json(a.out, {"summary": summary, "shapes": recs})
    print(json.dumps(summary), file=sys.stderr)


if __name__ == "__main__":
    main()
