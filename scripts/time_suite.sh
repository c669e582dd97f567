#!/usr/bin/env bash
# Time the test suite as CI runs it: a fresh clone of this checkout's HEAD, the README's set-up and test command,
# then the fast lane; the figures go to docs/reference/figures/test_suite.json and into the pages
# (python -m bedtask.reproduce.figures).  Takes as long as the suite does.
#
#     bash scripts/time_suite.sh [CLONE_DIR]
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
clone="${1:-$(mktemp -d)/bedtask}"
rm -rf "$clone"
git clone -q "$repo" "$clone"
cd "$clone"
t0=$(date +%s)
bash scripts/setup.sh --test
t1=$(date +%s)
# the README's test command, with a report of every test's time
.venv/bin/python -m pytest -q -n auto --dist loadfile --junitxml="$clone/full.xml" || true
.venv/bin/python -m pytest -q -n auto --dist loadfile -m "not slow" --junitxml="$clone/fast.xml" || true
"$repo/.venv/bin/python" "$repo/scripts/suite_figures.py" --full "$clone/full.xml" --fast "$clone/fast.xml" \
  --setup-s $((t1 - t0)) --commit "$(git rev-parse --short HEAD)" --out "$repo/docs/reference/figures/test_suite.json"
cd "$repo" && .venv/bin/python -m bedtask.reproduce.figures
