#!/usr/bin/env bash
# Set up bedtask on a fresh Debian 12 / Python 3.11 machine (run as root, or with sudo for apt-get).
#   - system packages for headless rendering (Mesa EGL), through apt-get, only if missing;
#   - a virtual environment at .venv/ in the checkout with bedtask and its Python dependencies.
#   --ros: also ROS 1 from Debian's own packages (rospy, actionlib, tf2_ros, the message packages, genpy) and the
#          message packages Debian lacks, generated into .venv (drivers/ros/genmsgs.py): for the real robots
#          (--driver hsr|fetch) and `bedtask ros-sim`.  Not needed for the simulated robots or the main job.
#   --test: the test tools, a headless browser, and ROS (the ROS tests start their own roscore); implies --ros.
# Idempotent: a second run installs nothing new.  Usage: bash scripts/setup.sh [--ros] [--test]
set -euo pipefail
cd "$(dirname "$0")/.."

WITH_ROS=0; WITH_TEST=0
for arg in "$@"; do
  case "$arg" in
    --ros) WITH_ROS=1 ;;
    --test) WITH_TEST=1; WITH_ROS=1 ;;
    *) echo "usage: bash scripts/setup.sh [--ros] [--test]   (unknown option: $arg)" >&2; exit 2 ;;
  esac
done

APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2)
# --test also needs a headless browser for the human click interface's end-to-end test (selenium drives it)
TEST_APT_PACKAGES=(chromium chromium-driver)
# ROS 1 (the Noetic-era core Debian 12 ships): the client libraries, the message packages with their definitions
# (/usr/share/*/msg, which genpy reads), genpy/genmsg, and actionlib's genaction.py (the message tests use it)
ROS_APT_PACKAGES=(ros-core python3-rospy python3-actionlib python3-tf2-ros python3-tf2-msgs python3-genpy
  python3-genmsg python3-std-msgs python3-actionlib-msgs python3-geometry-msgs python3-sensor-msgs
  python3-trajectory-msgs python3-nav-msgs python3-move-base-msgs ros-std-msgs ros-actionlib-msgs ros-geometry-msgs
  ros-sensor-msgs ros-trajectory-msgs ros-nav-msgs ros-move-base-msgs libactionlib-msgs-dev)
[ "$WITH_TEST" = 1 ] && APT_PACKAGES+=("${TEST_APT_PACKAGES[@]}")
[ "$WITH_ROS" = 1 ] && APT_PACKAGES+=("${ROS_APT_PACKAGES[@]}")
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
# everything: the simulation, the networks, Ray, the statistics, bag reading and the calibration ([sim], [learning],
# [dist], [stats], [bags], [research]); --ros adds the robots' kinematics ([ros]), --test the test tools ([test])
extras="sim,learning,dist,stats,bags,research"
[ "$WITH_ROS" = 1 ] && extras+=",ros"
[ "$WITH_TEST" = 1 ] && extras+=",test"
extras="[$extras]"
# -c: the exact versions the figures in docs/ were measured with (scripts/constraints.txt)
echo "[setup] pip install -e .${extras} -c scripts/constraints.txt"
.venv/bin/python -m pip install -q --disable-pip-version-check -c scripts/constraints.txt -e ".${extras}"
export MUJOCO_GL=${MUJOCO_GL:-egl}
.venv/bin/python -c "import mujoco, bedtask; print('[setup] ok: bedtask', bedtask.__version__, '| mujoco', mujoco.__version__)"
if [ "$WITH_ROS" = 1 ]; then
  .venv/bin/python -m bedtask_drivers.ros.genmsgs
  .venv/bin/python -c "from bedtask_drivers.ros.rosenv import require_ros; require_ros('setup.sh --ros')
import rospy, actionlib, tf2_ros, control_msgs.msg, tmc_control_msgs.msg, bedtask_msgs.srv, pinocchio
print('[setup] ok: ROS 1 (rospy, actionlib, tf2_ros, messages) | pinocchio', pinocchio.__version__)"
fi
