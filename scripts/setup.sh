#!/usr/bin/env bash
# Idempotent set-up for a fresh machine: system libraries, the virtual environment, pinned CPU
# torch and the package with its extras. Called by `make` (demo, test); safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"

# System libraries: open3d needs libusb-1.0-0; MuJoCo renders off-screen through EGL (libegl1,
# libgl1); open3d and torch use OpenMP (libgomp1).
missing=()
for pkg in libusb-1.0-0 libegl1 libgl1 libgomp1; do
  if command -v dpkg-query >/dev/null 2>&1; then
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "[setup] installing system packages: ${missing[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
  else
    echo "[setup] missing system packages: ${missing[*]}" >&2
    echo "[setup] install them with: sudo apt-get install -y ${missing[*]}" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip -q --disable-pip-version-check)
# The pinned CPU build of torch first: any other request would fetch a multi-GB CUDA build.
if ! "$VENV/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '2.13.0')" 2>/dev/null; then
  echo "[setup] installing torch==2.13.0 (CPU)"
  "${PIP[@]}" install torch==2.13.0
fi
# all: every optional backend (torch, open3d, gtsam, kiss-icp, opencv, mujoco, plots);
# dev: the test tools, Ray (so the Ray engine is tested) and the linters (ruff, import-linter).
echo "[setup] installing logogeo with its extras"
"${PIP[@]}" install -e ".[all,dev]"
"$VENV/bin/python" -c "import sys, torch; v = torch.__version__.split('+')[0]; \
sys.exit(None if v == '2.13.0' else f'[setup] torch {v} replaced the pinned 2.13.0')"
