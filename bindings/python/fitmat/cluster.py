"""`fitmat batch` on a Dask cluster: one task per dataset, each fitted through the C API
(fm_batch_fit) on its worker's own device, then the same index.html and summary.csv.

    import fitmat
    outcomes = fitmat.batch(["scans/kapton", "scans/felt"], "library")           # a LocalCluster here
    outcomes = fitmat.batch(paths, "library", scheduler="tcp://host:8786")      # an existing cluster
    outcomes = fitmat.batch(paths, "library", client=my_client)

From a shell: python -m fitmat.cluster DATASET... --out DIR [--scheduler tcp://host:8786]

The output folder is the one `fitmat batch` writes with the same options: the same names
(fm_batch_plan), the same material folders (fm_batch_fit) and the same index
(fm_batch_index). Datasets whose inputs are unchanged since their last fit are skipped,
whichever of the two fitted them. The output folder must be one file system that every
worker sees.
"""
import argparse
import ctypes
import json
import os
import sys
import time

from . import ENCODINGS, _check, fit_options
from . import _take_string as _take
from ._lib import lib

# One context per worker process and backend, made on the first task that needs it.
_contexts = {}

# The keyword arguments of fitmat.fit_options() that a batch passes on to each fit.
FIT_KEYS = ("grid", "encoding", "optimizer", "folds", "smoothing_deg", "glossy", "diffuse_model", "base")


def plan(datasets):
    """[{"name", "dataset"}]: the output folder name of each dataset, as `fitmat batch` names them."""
    arr = (ctypes.c_char_p * max(1, len(datasets)))(*[os.fsencode(os.fspath(d)) for d in datasets])
    p = ctypes.c_void_p()
    _check(lib.fm_batch_plan(ctypes.byref(p), arr, len(datasets)))
    return json.loads(_take(p))


def fit_task(dataset, out, name, options, backend="auto"):
    """Runs on a worker: fits one dataset into out/name; returns its outcome dict."""
    from . import Context

    if backend not in _contexts:
        _contexts[backend] = Context(backend)
    ctx = _contexts[backend]
    o = fit_options(correct=options["correct"], **{k: options[k] for k in FIT_KEYS})
    p = ctypes.c_void_p()
    _check(lib.fm_batch_fit(ctypes.byref(p), ctx.handle, os.fsencode(dataset), os.fsencode(out), name.encode(), ctypes.byref(o),
                            1 if options["diagnose"] else 0))
    outcome = json.loads(_take(p))
    outcome["worker_pid"] = os.getpid()
    return outcome


def write_index(out, outcomes):
    """index.html and summary.csv of `out`, one row per outcome in order."""
    keep = [{k: o[k] for k in ("name", "dataset", "status", "error", "seconds")} for o in outcomes]
    _check(lib.fm_batch_index(os.fsencode(os.fspath(out)), json.dumps(keep).encode()))


def batch(datasets, out, client=None, scheduler=None, workers=None, grid=16, encoding="float", optimizer="neldermead", folds=5,
          smoothing_deg=0.0, glossy="simple_glossy", diffuse_model="fujii", base="physical", diagnose=True, correct=True,
          backend="auto", log=None):
    """Fits every dataset as a task on dask.distributed and writes out/index.html.

    client: a dask.distributed.Client to use; scheduler: the address of an existing
    scheduler ("tcp://host:8786"); diagnose and correct as `fitmat batch`'s --no-diagnose and
    --no-correct, the fit options as fitmat.fit's; neither client nor scheduler: a LocalCluster of `workers` single-threaded
    processes (default: one per CPU core, at most one per dataset). `log(line)` receives
    a progress line as each dataset ends (default: stderr). Returns the outcomes, in the
    order of `datasets`; each has name, dataset, status ("fitted", "skipped", "failed"),
    error and seconds."""
    from dask.distributed import Client, LocalCluster, as_completed

    fit_options(grid=grid, encoding=encoding, optimizer=optimizer, folds=folds, smoothing_deg=smoothing_deg, glossy=glossy,
                diffuse_model=diffuse_model, base=base)   # checks them before any task starts
    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    items = plan(datasets)
    out = os.path.abspath(os.fspath(out))
    options = {"grid": grid, "encoding": encoding, "optimizer": optimizer, "folds": folds, "smoothing_deg": smoothing_deg,
               "glossy": glossy, "diffuse_model": diffuse_model, "base": base, "diagnose": bool(diagnose), "correct": bool(correct)}
    cluster = own = None
    if client is None:
        if scheduler:
            client = own = Client(scheduler)
        else:
            n = workers or max(1, min(os.cpu_count() or 1, len(items)))
            # One OpenMP thread per worker process: the processes share the cores.
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   env={"OMP_NUM_THREADS": "1"})
            client = own = Client(cluster)
    try:
        t0 = time.monotonic()
        futures = {client.submit(fit_task, os.path.abspath(it["dataset"]), out, it["name"], options, backend, pure=False): i
                   for i, it in enumerate(items)}
        outcomes = [None] * len(items)
        for done, fut in enumerate(as_completed(futures), 1):
            o = fut.result()
            outcomes[futures[fut]] = o
            what = o["status"] + (f" in {o['seconds']:.1f} s" if o["status"] == "fitted" else "") + (f": {o['error']}" if o["error"] else "")
            log(f"fitmat: [{done}/{len(items)}] {o['name']}: {what} ({time.monotonic() - t0:.0f} s)")
        write_index(out, outcomes)
        return outcomes
    finally:
        if own is not None:
            own.close()
        if cluster is not None:
            cluster.close()


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m fitmat.cluster", description="fitmat batch on a Dask cluster: one task per dataset.")
    ap.add_argument("datasets", nargs="+", metavar="DATASET", help="fitmat-scan/1 folders")
    ap.add_argument("--out", required=True, help="output folder (every worker must see it)")
    ap.add_argument("--scheduler", help="address of an existing scheduler, tcp://host:8786 (default: a LocalCluster here)")
    ap.add_argument("--workers", type=int, help="LocalCluster worker processes (default: one per core)")
    ap.add_argument("--grid", type=int, default=16)
    ap.add_argument("--encoding", choices=sorted(ENCODINGS), default="float")
    ap.add_argument("--optimizer", default="neldermead")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--smoothing", type=float, default=0.0, help="Gaussian smoothing of the factor curves, deg")
    ap.add_argument("--glossy", choices=["simple_glossy", "ggx", "beckmann"], default="simple_glossy")
    ap.add_argument("--diffuse-model", choices=["fujii", "classic"], default="fujii")
    ap.add_argument("--base", choices=["physical", "single"], default="physical")
    ap.add_argument("--no-diagnose", action="store_true")
    ap.add_argument("--no-correct", action="store_true", help="diagnose, but fit without its corrections")
    ap.add_argument("--backend", choices=["auto", "cpu", "vulkan"], default="auto")
    a = ap.parse_args(argv)
    outcomes = batch(a.datasets, a.out, scheduler=a.scheduler, workers=a.workers, grid=a.grid, encoding=a.encoding,
                     optimizer=a.optimizer, folds=a.folds, smoothing_deg=a.smoothing, glossy=a.glossy, diffuse_model=a.diffuse_model,
                     base=a.base, diagnose=not a.no_diagnose, correct=not a.no_correct, backend=a.backend)
    counts = {s: sum(o["status"] == s for o in outcomes) for s in ("fitted", "skipped", "failed")}
    print(f"{len(outcomes)} datasets: {counts['fitted']} fitted, {counts['skipped']} unchanged, {counts['failed']} failed "
          f"-> {os.path.join(a.out, 'index.html')}")
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
