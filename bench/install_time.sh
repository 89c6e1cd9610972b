#!/usr/bin/env bash
# Time a fresh install of the package, step by step, the way the Makefile does it (uv) or the way it did
# before (pip only), in a fresh clone of this repository, so that the two are compared on the same machine
# in the same run:
#     bash bench/install_time.sh uv    # then: bash bench/install_time.sh pip
# Prints one line of seconds per step. The clone goes to a temporary directory, removed at the end.
set -euo pipefail
mode="${1:?usage: install_time.sh uv|pip}"
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
git clone -q "$repo" "$work/clone"
cd "$work/clone"
now() { date +%s.%N; }
t0=$(now)
python3.11 -m venv .venv
t1=$(now)
case "$mode" in
  uv)
    .venv/bin/python -m pip install --quiet torch==2.13.0 uv==0.13.15 2>/dev/null
    t2=$(now)
    .venv/bin/python -m uv pip install --quiet --compile-bytecode --python .venv/bin/python -e .
    ;;
  pip)
    .venv/bin/python -m pip install --quiet --upgrade pip 2>/dev/null
    .venv/bin/python -m pip install --quiet torch==2.13.0 2>/dev/null
    t2=$(now)
    .venv/bin/python -m pip install --quiet -e . 2>/dev/null
    ;;
  *) echo "mode must be uv or pip, not $mode" >&2; exit 2;;
esac
t3=$(now)
.venv/bin/python -c "import torch, d3rlpy, prefect, mlflow, Box2D"
printf '%s: venv %.1f s, torch %.1f s, the package %.1f s, total %.1f s\n' "$mode" \
  "$(echo "$t1 - $t0" | bc)" "$(echo "$t2 - $t1" | bc)" "$(echo "$t3 - $t2" | bc)" "$(echo "$t3 - $t0" | bc)"
