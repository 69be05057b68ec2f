# Sourced by every shell study (`source "$(dirname "$0")/preamble.sh"`): strict mode, the
# repository root as the working folder, and F, the fitmat the study runs.
#
# F is a private copy of this tree's build, made when the study starts and removed when it
# ends, unless FITMAT=PATH names another fitmat. A study runs for minutes to hours, and the
# built binary loads libfitmat.so.0 through its RUNPATH (this tree's build/capi), so a
# rebuild during the study would change what the rest of it executes. The copy holds both,
# and its launcher puts its own folder first on LD_LIBRARY_PATH, which the dynamic loader
# searches before a RUNPATH.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

if [ -n "${FITMAT:-}" ]; then
  F=$FITMAT
else
  [ -x build/tools/fitmat ] || { echo "study: build first (scripts/build.sh)" >&2; exit 2; }
  study_copy=$(mktemp -d "${TMPDIR:-/tmp}/fitmat-study.XXXXXX")
  trap 'rm -rf "$study_copy"' EXIT
  cp build/tools/fitmat "$study_copy/fitmat.bin"
  cp -L build/capi/libfitmat.so.0 "$study_copy/libfitmat.so.0"
  cat > "$study_copy/fitmat" <<SH
#!/bin/sh
LD_LIBRARY_PATH="$study_copy\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}" exec "$study_copy/fitmat.bin" "\$@"
SH
  chmod +x "$study_copy/fitmat"
  F=$study_copy/fitmat
fi
export F

