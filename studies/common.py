"""What the Python studies share: the fitmat they run, and their atomic JSON output.

A study runs for minutes to hours, and the built binary loads libfitmat.so.0 through its
RUNPATH (this tree's build/capi), so a rebuild during the study would change what the rest of
it executes. fitmat() therefore returns a private copy of the build (binary and library, with
a launcher that puts the copy first on LD_LIBRARY_PATH, which the loader searches before a
RUNPATH), removed when the study exits, unless --fitmat names another fitmat.
"""
import atexit
import json
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def add_fitmat_option(parser):
    parser.add_argument("--fitmat", help="the fitmat to run (default: a private copy of build/tools/fitmat)")


def fitmat(path=None):
    # The studies run two fitmat processes at a time on two cores: one OpenMP thread each
    # unless told otherwise, as the test command's ctest -j2, or their threads spin-wait on
    # each other (a diagnosis ran about three times slower).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if path:
        return path
    binary = os.path.join(ROOT, "build", "tools", "fitmat")
    if not os.access(binary, os.X_OK):
        sys.exit("study: build first (scripts/build.sh)")
    copy = tempfile.mkdtemp(prefix="fitmat-study.")
    atexit.register(shutil.rmtree, copy, True)
    shutil.copy2(binary, os.path.join(copy, "fitmat.bin"))
    shutil.copy2(os.path.join(ROOT, "build", "capi", "libfitmat.so.0"), os.path.join(copy, "libfitmat.so.0"))
    launcher = os.path.join(copy, "fitmat")
    with open(launcher, "w") as f:
        f.write(f'#!/bin/sh\nOMP_NUM_THREADS="${{OMP_NUM_THREADS:-1}}" LD_LIBRARY_PATH="{copy}${{LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}}" '
                f'exec "{copy}/fitmat.bin" "$@"\n')
    os.chmod(launcher, 0o755)
    return launcher


def measured_names(fitmat):
    """The measured shapes fitmat synth knows (measured:NAME), from its --list."""
    out = subprocess.run([fitmat, "synth", "--list"], capture_output=True, text=True, check=True).stdout
    return [l.strip() for l in out.splitlines() if l.strip().startswith("measured:")]


def write_text(path, text):
    """Writes `text` to `path` atomically (a temporary sibling, then a rename)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".study.")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


def write_json(path, document):
    """Writes `document` to `path` as JSON, atomically."""
    write_text(path, json.dumps(document, indent=1) + "\n")
