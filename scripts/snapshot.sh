#!/usr/bin/env bash
# A copy of the built fitmat that keeps running while this tree rebuilds, for the long
# scripts (detection_rates.sh, false_alarms.sh, transfer.sh) through FITMAT=DIR/fitmat.
# The binary alone is not one: it loads libfitmat.so.0 through its RUNPATH, this tree's
# build/capi, so a rebuild during a run changes what the rest of the run executes. The
# copy holds both, and DIR/fitmat runs the binary with DIR first on LD_LIBRARY_PATH
# (which the dynamic loader searches before a RUNPATH).
#   scripts/snapshot.sh DIR
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:?usage: scripts/snapshot.sh DIR}
[ -x build/tools/fitmat ] || { echo "snapshot: build first (README, set-up)" >&2; exit 2; }
mkdir -p "$dir"
cp build/tools/fitmat "$dir/fitmat.bin"
cp -L build/capi/libfitmat.so.0 "$dir/libfitmat.so.0"
cat > "$dir/fitmat.tmp" <<SH
#!/bin/sh
LD_LIBRARY_PATH="$(cd "$dir" && pwd)\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}" exec "$(cd "$dir" && pwd)/fitmat.bin" "\$@"
SH
chmod +x "$dir/fitmat.tmp"
mv "$dir/fitmat.tmp" "$dir/fitmat"
echo "$dir/fitmat"
