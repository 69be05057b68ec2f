#!/usr/bin/env bash
# The reinforcement-learning study of docs/rl.md in one command: installs what it needs
# (fitmat's build, and the study's Python packages into .venv: Stable-Baselines3 with
# PyTorch, Gymnasium, cma, NLopt's Python module), then runs studies/rl/study.py, which
# writes rl.json and the figures into OUT (default studies/results/rl). Safe to run again.
# Extra arguments go to study.py (--quick: a smoke run of a minute).
#
#   studies/rl/run.sh [OUT] [study.py options]
set -euo pipefail
cd "$(dirname "$0")/../.."
out=studies/results/rl
if [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; then out=$1; shift; fi
scripts/deps.sh
scripts/build.sh
scripts/python.sh
.venv/bin/python -m pip install -q -e 'bindings/python[rl-study]'
# The fix found by the ablation (docs/rl.md): the changes whose conditions it combines.
exec .venv/bin/python studies/rl/study.py "$out" --fixed reward_negative_relative,gamma_0 "$@"
