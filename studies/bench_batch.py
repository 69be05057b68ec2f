"""Materials per minute of a batch fit, three ways in one run: `fitmat batch --jobs 1`,
`fitmat batch --jobs 2` and the Dask path (fitmat.batch on a two-worker LocalCluster),
each into a fresh output folder from the same synthetic library.

    .venv/bin/python studies/bench_batch.py [--materials N] [--grid N] [--no-diagnose] [--json FILE]
"""
import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fitmat import cluster

ROOT = Path(__file__).resolve().parents[1]


def cli_path():
    env = os.environ.get("FITMAT_CLI")
    if env:
        return env
    found = sorted(ROOT.glob("build*/tools/fitmat")) or [Path(shutil.which("fitmat") or "fitmat")]
    return str(found[0])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="studies/bench_batch.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--materials", type=int, default=11, help="how many of the synthetic library's materials (default: all 11)")
    ap.add_argument("--grid", type=int, default=16)
    ap.add_argument("--no-diagnose", action="store_true", help="fit only")
    ap.add_argument("--json", help="write the figures here too")
    a = ap.parse_args(argv)
    cli = cli_path()
    names = [line.split(":")[0].strip() for line in subprocess.run([cli, "synth", "--list"], check=True, capture_output=True,
                                                                    text=True).stdout.splitlines()[1:] if line.startswith("    ")
             and not line.startswith("      ")]
    names = [n for n in names if " " not in n][: a.materials]
    work = Path(tempfile.mkdtemp(prefix="fitmat-bench-batch-"))
    try:
        datasets = []
        for seed, name in enumerate(names, 1):
            subprocess.run([cli, "synth", work / "lib" / name, "--material", name, "--seed", str(seed)], check=True, capture_output=True)
            datasets.append(work / "lib" / name)
        extra = ["--no-diagnose"] if a.no_diagnose else []
        rows = []
        for jobs in (1, 2):
            t0 = time.monotonic()
            r = subprocess.run([cli, "batch", *map(str, datasets), "--out", str(work / f"jobs{jobs}"), "--grid", str(a.grid), "--jobs",
                                str(jobs), "--progress", "lines", *extra], capture_output=True, text=True)
            s = time.monotonic() - t0
            if r.returncode != 0:
                sys.exit(f"fitmat batch --jobs {jobs} failed: {r.stderr}")
            rows.append({"path": f"fitmat batch --jobs {jobs}", "seconds": s, "materials_per_minute": 60 * len(datasets) / s})
            print(f"{rows[-1]['path']:28s} {s:8.1f} s  {rows[-1]['materials_per_minute']:6.2f} materials/min", flush=True)
        t0 = time.monotonic()
        outcomes = cluster.batch(datasets, work / "dask", workers=2, grid=a.grid, diagnose=not a.no_diagnose, log=lambda s: None)
        s = time.monotonic() - t0
        if any(o["status"] != "fitted" for o in outcomes):
            sys.exit("the Dask path failed: " + json.dumps(outcomes))
        rows.append({"path": "fitmat.batch (Dask, 2 workers)", "seconds": s, "materials_per_minute": 60 * len(datasets) / s})
        print(f"{rows[-1]['path']:28s} {s:8.1f} s  {rows[-1]['materials_per_minute']:6.2f} materials/min", flush=True)
        same = (work / "jobs1" / "summary.csv").read_text() == (work / "dask" / "summary.csv").read_text() == \
            (work / "jobs2" / "summary.csv").read_text()
        print(f"{len(datasets)} materials at {a.grid} x {a.grid}{', fit only' if a.no_diagnose else ', with diagnosis'}; "
              f"--jobs 2 / --jobs 1: {rows[0]['seconds'] / rows[1]['seconds']:.2f}x; summary.csv identical on all three: {same}")
        if a.json:
            with open(a.json, "w") as f:
                json.dump({"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores", "materials": len(datasets),
                           "grid": a.grid, "diagnose": not a.no_diagnose, "runs": rows, "identical_summaries": same}, f, indent=1)
        return 0 if same else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
