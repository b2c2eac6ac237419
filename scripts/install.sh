#!/usr/bin/env bash
# One-command install of grare-sim on a fresh Debian/Ubuntu machine without a display:
# system libraries for headless MuJoCo rendering (EGL, with OSMesa as fallback), then
# the package in editable mode with its pinned CPU PyTorch, the test extra and the Ray extra.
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
# torch==2.13.0 is pinned in pyproject.toml; on a machine with pip's extra index for the CPU
# build this avoids the multi-GB CUDA wheel.
"$PY" -m pip install -q -e ".[dev,ray]"
"$PY" -c "import grare_sim, mujoco, torch, mink, ompl, rerun, coacd, trimesh; print('grare-sim installed:', grare_sim.__version__, '| MUJOCO_GL =', __import__('os').environ['MUJOCO_GL'])"
