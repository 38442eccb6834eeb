#!/usr/bin/env bash
# Create .venv (Python 3.11+) and install segctl with its test tools. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
python_bin="${PYTHON:-$(command -v python3.11 || command -v python3)}"
if [ ! -x .venv/bin/python ]; then
  "$python_bin" -m venv .venv
fi
# torch 2.13.0 first: on this project's machines it is a local CPU build (no download).
.venv/bin/python -m pip install --quiet --disable-pip-version-check "torch==2.13.0" 2>&1 | grep -v "is ignored" || true
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e . 2>&1 | grep -v "is ignored" || true
.venv/bin/python -c "import segctl, torch, numba, h5py" || { echo "setup failed" >&2; exit 1; }
# segctl's own bytecode once: where PYTHONDONTWRITEBYTECODE is set, every process (the tests start
# hundreds) would otherwise compile its sources again
.venv/bin/python -m compileall -q segctl
# compile the kernels once, into numba's cache: the first command (and every parallel test worker)
# then loads them instead of compiling (segctl/warm.py); on one core, while the test tools install
.venv/bin/python -m segctl.warm &
warm=$!
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".[dev]" 2>&1 | grep -v "is ignored" || true
wait "$warm" || { echo "setup failed: the kernels did not compile (python -m segctl.warm)" >&2; exit 1; }
