#!/usr/bin/env bash
# Set up a virtual environment in .venv with everything the toolkit needs.
# Debian's libusb-1.0-0 is a system library Open3D links against.
# --with-browser also installs Debian's chromium, which tests/test_report.py opens the report in.
# Which PyTorch build: by default whatever pip's configured index serves for torch==2.13.0 (on PyPI,
# Linux x86-64, the CUDA build with its nvidia-* libraries, GPU or not); --cpu takes PyTorch's CPU
# wheels index, and TORCH_INDEX=URL any other index (pip --index-url). The last line says which
# build was installed and how big .venv is. To switch builds, remove .venv first.
set -euo pipefail
cd "$(dirname "$0")/.."
WITH_BROWSER=0
CPU_INDEX=https://download.pytorch.org/whl/cpu
TORCH_INDEX=${TORCH_INDEX:-}
WANT_CPU=0
for arg in "$@"; do
  case "$arg" in
    --with-browser) WITH_BROWSER=1 ;;
    --cpu) WANT_CPU=1; TORCH_INDEX=$CPU_INDEX ;;
    *) echo "usage: [TORCH_INDEX=URL] scripts/setup.sh [--with-browser] [--cpu]" >&2; exit 2 ;;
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
# torch first, pinned; the project's looser torch range is then already met.
.venv/bin/python -m pip install -q "torch==2.13.0" ${TORCH_INDEX:+--index-url "$TORCH_INDEX"}
.venv/bin/python -m pip install -q -e ".[test,ray,deploy,lerobot,tensorboard]"
if [ "$WANT_CPU" = 1 ]; then
  .venv/bin/python scripts/torch_build.py --require-cpu
else
  .venv/bin/python scripts/torch_build.py
fi
