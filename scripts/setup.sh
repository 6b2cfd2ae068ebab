#!/usr/bin/env bash
# Set up HandTrack on Debian: system libraries (needs root, skipped when already present),
# then a virtual environment in .venv with the pinned versions.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages: Python venv, a virtual X server for headless runs and tests, and the
# X/GL libraries that Qt's xcb plugin and VTK's OpenGL need. Only this part needs root.
DEBS="python3 python3-venv python3-pip xvfb xauth libgl1 libegl1 libglx-mesa0 libxkbcommon0 libxkbcommon-x11-0
libxcb-cursor0 libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-randr0 libxcb-render-util0 libxcb-shape0
libxcb-xinerama0 libxcb-xkb1 libfontconfig1 libdbus-1-3 libxrender1 libxt6"
missing=""
for p in $DEBS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" -eq 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: these Debian packages are missing and need root to install:$missing" >&2
    echo "setup: ask an administrator to run: sudo apt-get install$missing" >&2
    exit 1
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c scripts/constraints.txt -e ".[test]"

# Compile the numba kernels into their on-disk cache now (about 40 s the first time, a few
# seconds afterwards): numba holds the GIL while compiling, which would stall the app's window.
.venv/bin/python -m handtrack.jit
