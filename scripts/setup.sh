#!/usr/bin/env bash
# Set up mvpdata from scratch in ./.venv: system library for open3d, CPU torch, the package.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "setup: open3d needs libusb-1.0 (apt-get install libusb-1.0-0)" >&2
  fi
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
# the CPU build first: a bare 'torch' would pull a CUDA build of several GB
.venv/bin/pip install -q torch==2.13.0
.venv/bin/pip install -q -e '.[test]'
.venv/bin/python -c "import mvpdata, open3d, pybullet_data, zarr, torch; print('mvpdata', mvpdata.__version__, 'ready')"
