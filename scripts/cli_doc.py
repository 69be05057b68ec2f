#!/usr/bin/env python3
"""Keeps docs/cli.md's option blocks equal to the CLI's own --help.

    scripts/cli_doc.py FITMAT [--check]

Each block in docs/cli.md between `<!-- help: COMMAND -->` and `<!-- end help -->` is replaced by
`FITMAT COMMAND --help` (the top-level help for COMMAND `fitmat`), with the binary's path shown as
`fitmat`. With --check nothing is written: the script exits 1, naming the stale commands, when a
block differs, and 2 when a command of the CLI has no block.
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "cli.md")
BLOCK = re.compile(r"(<!-- help: (\S+) -->\n)(.*?)(<!-- end help -->)", re.S)


def help_text(fitmat, command):
    args = [fitmat, "--help"] if command == "fitmat" else [fitmat, command, "--help"]
    out = subprocess.run(args, capture_output=True, text=True, check=True).stdout
    return out.replace(fitmat, "fitmat").rstrip() + "\n"


def subcommands(fitmat):
    text = help_text(fitmat, "fitmat")
    body = text.split("Subcommands:", 1)[1]
    return [line.split()[0] for line in body.splitlines() if line.startswith("  ") and line.strip()]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fitmat", help="the fitmat binary whose --help the blocks must match")
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 when a block is stale")
    a = ap.parse_args()
    with open(DOC, encoding="utf-8") as f:
        doc = f.read()
    stale = []

    def fill(m):
        fresh = "```text\n" + help_text(a.fitmat, m.group(2)) + "```\n"
        if m.group(3) != fresh:
            stale.append(m.group(2))
        return m.group(1) + fresh + m.group(4)

    new = BLOCK.sub(fill, doc)
    documented = {m.group(2) for m in BLOCK.finditer(doc)}
    missing = [c for c in ["fitmat"] + subcommands(a.fitmat) if c not in documented]
    if missing:
        print(f"{DOC}: no help block for: {', '.join(missing)}", file=sys.stderr)
        sys.exit(2)
    if a.check:
        if stale:
            print(f"{DOC}: the --help of {', '.join(stale)} changed; run scripts/cli_doc.py build/tools/fitmat",
                  file=sys.stderr)
            sys.exit(1)
        return
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(DOC), prefix=".cli.md.")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(new)
    os.replace(tmp, DOC)


if __name__ == "__main__":
    main()
