#!/usr/bin/env bash
# One-command install of grare-sim on a fresh Debian/Ubuntu machine without a display:
# system libraries for headless MuJoCo rendering (EGL, with OSMesa as fallback), then every
# Python dependency at the exact version and hash of requirements.lock (CPU PyTorch, the test
# and Ray extras included), then the package itself in editable mode. The lock is made for
# CPython 3.11 on Linux x86_64; elsewhere, or for a library install, use `pip install -e .`
# (compatible ranges) and check what you got with `grare-sim doctor`.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
if command -v apt-get >/dev/null; then
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    libegl1 libgl1-mesa-dri libopengl0 libosmesa6 libglib2.0-0 >/dev/null
fi
PY=${PYTHON:-python3}
# torch==2.13.0+cpu comes from PyTorch's CPU index: where pip has no copy of it, run this script with
# PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu
"$PY" -m pip install -q --require-hashes --no-deps -r requirements.lock
"$PY" -m pip install -q --no-deps -e .
"$PY" -c "import grare_sim, mujoco, torch, mink, ompl, rerun, coacd, trimesh; print('grare-sim installed:', grare_sim.__version__, '| MUJOCO_GL =', __import__('os').environ['MUJOCO_GL'])"
"$PY" -m grare_sim.cli doctor --lock-only
