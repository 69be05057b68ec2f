#!/usr/bin/env python3
"""Runs `fitmat bench` and writes its figures into docs/performance.md.

    studies/performance.py [--fitmat PATH] [--json studies/results/bench.json] [--from JSON] [--rounds N]

Runs `FITMAT bench --json JSON` (every backend, the grid search, the per-hit evaluation and the
diagnoses) on every core (OMP_NUM_THREADS, if set, says how many), then replaces the block between
`<!-- bench -->` and `<!-- end bench -->` in docs/performance.md by tables made from that JSON,
naming the machine, the commit and the command.
With --from, no bench runs: the block is made from an existing JSON. Needs the machine to itself:
the scalar baseline runs on one thread, and load beside it moves every ratio.
"""
import argparse
import json
import os
import subprocess
import sys

import common

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "performance.md")
BEGIN, END = "<!-- bench -->", "<!-- end bench -->"


def mrays(r):
    return f"{r['rays_per_s'] / 1e6:,.0f}"


def table(j):
    backends = j["backends"]
    names = [n for n in ("scalar", "cpu", "vulkan") if n in backends and "batches" in backends[n]]
    sizes = sorted({int(p) for n in names for p in backends[n]["batches"]})
    fsizes = sorted({int(p) for n in names for p in backends[n].get("with_factors", {})})
    cols = [(str(p), "batches", f"P = {p}") for p in sizes] + [(str(p), "with_factors", f"P = {p}+f") for p in fsizes]
    out = ["| backend | " + " | ".join(c[2] for c in cols) + " |", "| --- |" + " --- |" * len(cols)]
    for n in names:
        b = backends[n]
        cells = [mrays(b[t][p]) if p in b.get(t, {}) else "–" for p, t, _ in cols]
        out.append(f"| {n}, M rays/s | " + " | ".join(cells) + " |")
        if n != "scalar":
            cells = [f"{b[t][p]['ratio_to_scalar']:.1f}" if p in b.get(t, {}) and "ratio_to_scalar" in b[t][p] else "–"
                     for p, t, _ in cols]
            out.append(f"| {n}, × scalar | " + " | ".join(cells) + " |")
    return out


def block(j, commit, command):
    lines = [f"Machine: {j['machine']}" + (f"; Vulkan device: {j['backends']['vulkan']['device']}"
                                           if "device" in j["backends"].get("vulkan", {}) else "") + ".",
             f"Commit {commit}, `{command}`.", ""]
    lines += ["Forward model, ray evaluations per second (one ray = one sub-ray of one beam for one parameter set,",
              "grid accumulation included; `+f` with a 256-cell, 360-row factor table):", ""]
    lines += table(j)
    lines.append("")
    if "grid_search_s" in j:
        lines.append(f"- The full grid search (2 × 64 × 64 parameter sets) took {j['grid_search_s']:.2f} s on "
                     f"{j['grid_search_backend']}.")
    for n, b in j["backends"].items():
        if "first_call_s" in b:
            lines.append(f"- {n}: first call {b['first_call_s']:.3f} s, per call at P = 1 {b['per_call_s_at_p1'] * 1e3:.1f} ms.")
    for where, ev in j.get("evaluate", {}).items():
        rates = ", ".join(f"{ev[k]['hits_per_s'] / 1e6:.0f}" for k in ("1000", "10000", "100000", "1000000") if k in ev)
        lines.append(f"- Per-hit evaluation (`fm_material_evaluate`) on {where}: {rates} M hits/s for 10³, 10⁴, 10⁵, 10⁶ hits.")
    diagnoses = j.get("diagnoses", [dict(j["diagnose"], scan="white paint, 2 deg offset")] if "diagnose" in j else [])
    if diagnoses:
        lines += ["", "Diagnoses of synth scans (90 steps, 16 x 16, cpu backend, seed 1), seconds per stage:", ""]
        for d in diagnoses:
            stages = ", ".join(f"{s['stage']} {s['seconds']:.1f}" for s in d.get("stages", []))
            lines.append(f"- {d['scan']}: **{d.get('seconds_with_grids', d['seconds']):.1f} s** ({stages}; {d['simulations']} simulations).")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    common.add_fitmat_option(ap)
    ap.add_argument("--json", default=os.path.join(ROOT, "studies", "results", "bench.json"))
    ap.add_argument("--from", dest="source", help="make the block from this JSON; run nothing")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    command = f"fitmat bench --rounds {a.rounds} --json {os.path.relpath(a.json, ROOT)}"
    ran = None
    if a.source:
        a.json = a.source
    else:
        # The code the bench runs, taken before it writes its JSON (a tracked file), and kept
        # in that JSON so that a later --from names it.
        ran = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        if subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                          text=True).stdout.strip():
            ran += " with uncommitted changes"
        # Every core, unless OMP_NUM_THREADS says otherwise: common.fitmat() runs a study's
        # fitmat on one thread, for studies that run two at a time.
        threads = os.environ.get("OMP_NUM_THREADS", str(os.cpu_count() or 1))
        fitmat = common.fitmat(a.fitmat)
        subprocess.run([fitmat, "bench", "--rounds", str(a.rounds), "--json", a.json], check=True,
                       env=dict(os.environ, OMP_NUM_THREADS=threads))
    with open(a.json, encoding="utf-8") as f:
        j = json.load(f)
    if ran is not None:
        j["commit"] = ran
        j["omp_threads"] = int(threads)
        common.write_json(a.json, j)
    commit = j.get("commit", "unknown")
    if "omp_threads" in j:
        command = f"OMP_NUM_THREADS={j['omp_threads']} {command}"
    with open(DOC, encoding="utf-8") as f:
        doc = f.read()
    if BEGIN not in doc or END not in doc:
        sys.exit(f"{DOC}: no {BEGIN} ... {END} block")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + BEGIN + "\n" + block(j, commit, command) + "\n" + END + tail
    common.write_text(DOC, new)


if __name__ == "__main__":
    main()
