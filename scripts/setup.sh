#!/usr/bin/env bash
# Set up bedtask on a fresh Debian 12 / Python 3.11 machine (run as root, or with sudo for apt-get).
#   - system packages for headless rendering (Mesa EGL), through apt-get, only if missing;
#   - a virtual environment at .venv/ in the checkout with bedtask and its Python dependencies.
# Idempotent: a second run installs nothing new.  Usage: bash scripts/setup.sh [--test]
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2)
# --test also needs a headless browser for the human click interface's end-to-end test (selenium drives it)
TEST_APT_PACKAGES=(chromium chromium-driver)
[ "${1:-}" = "--test" ] && APT_PACKAGES+=("${TEST_APT_PACKAGES[@]}")
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[setup] apt-get install ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
# everything: the simulation and the networks ([sim], [learning]); --test adds the test tools ([test])
extras="[sim,learning]"
[ "${1:-}" = "--test" ] && extras="[sim,learning,test]"
# -c: the exact versions the figures in docs/ were measured with (scripts/constraints.txt)
echo "[setup] pip install -e .${extras} -c scripts/constraints.txt"
.venv/bin/python -m pip install -q --disable-pip-version-check -c scripts/constraints.txt -e ".${extras}"
export MUJOCO_GL=${MUJOCO_GL:-egl}
.venv/bin/python -c "import mujoco, bedtask; print('[setup] ok: bedtask', bedtask.__version__, '| mujoco', mujoco.__version__)"
