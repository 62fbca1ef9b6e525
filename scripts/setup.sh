#!/usr/bin/env bash
# Set up a fresh machine: FFmpeg's shared libraries (torchcodec decodes LeRobot videos with them),
# a Python 3.12 virtual environment in .venv, and this package with its pinned dependencies.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! ldconfig -p | grep -q libavcodec; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq ffmpeg >/dev/null
fi

PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 12))'; then
  echo "Python >= 3.12 is required (lerobot 0.6 needs it); found $("$PY" --version). Set PYTHON=python3.12." >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
.venv/bin/python -m pip check
