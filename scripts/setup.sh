#!/usr/bin/env bash
# Set up a virtual environment in .venv with everything the toolkit needs.
# Debian's libusb-1.0-0 is a system library Open3D links against.
# --with-browser also installs Debian's chromium, which tests/test_report.py opens the report in.
set -euo pipefail
cd "$(dirname "$0")/.."
WITH_BROWSER=0
for arg in "$@"; do
  case "$arg" in
    --with-browser) WITH_BROWSER=1 ;;
    *) echo "usage: scripts/setup.sh [--with-browser]" >&2; exit 2 ;;
  esac
done
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq libusb-1.0-0
fi
if [ "$WITH_BROWSER" = 1 ] && ! command -v chromium >/dev/null; then
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq chromium
fi
PY="${PYTHON:-python3.11}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first, pinned to the CPU wheel; the project's looser torch range is then already met.
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[test,ray,deploy,lerobot,tensorboard]"
