#!/usr/bin/env bash
# Create .venv (Python 3.11+) and install segctl with its test tools. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
python_bin="${PYTHON:-$(command -v python3.11 || command -v python3)}"
if [ ! -x .venv/bin/python ]; then
  "$python_bin" -m venv .venv
fi
pip_install() {
  .venv/bin/python -m pip install --quiet --disable-pip-version-check "$@" 2>&1 | grep -v "is ignored" || true
}
# uv installs what pip would, several times faster (it unpacks and compiles bytecode in parallel); it
# reads no pip configuration, so the wheel folders pip is told of (where torch's CPU build lies on this
# project's machines) are passed on. Where uv cannot be had or fails, pip does the work.
install() {
  if [ -x .venv/bin/uv ]; then
    local links=() folder
    for folder in ${PIP_FIND_LINKS:-} $(.venv/bin/python -m pip config get global.find-links 2>/dev/null || true); do
      links+=(--find-links "$folder")
    done
    .venv/bin/uv pip install --quiet --python .venv/bin/python --compile-bytecode "${links[@]}" "$@" && return
  fi
  pip_install "$@"
}
[ -x .venv/bin/uv ] || pip_install uv
# torch 2.13.0 named exactly: on this project's machines it is a local CPU build (no download)
install "torch==2.13.0" -e .
.venv/bin/python -c "import segctl, torch, numba, h5py" || { echo "setup failed" >&2; exit 1; }
# segctl's own bytecode once: where PYTHONDONTWRITEBYTECODE is set, every process (the tests start
# hundreds) would otherwise compile its sources again
.venv/bin/python -m compileall -q segctl
# compile the kernels once, into numba's cache: the first command (and every parallel test worker)
# then loads them instead of compiling (segctl/warm.py); on one core, while the test tools install.
# SEGCTL_WARM_PROFILES names further CPU profiles (segctl/cpu_profile.py) to compile for meanwhile, on
# the core the install leaves idle (CI's second pass runs under x86-64-v2)
.venv/bin/python -m segctl.warm &
warms=("$!")
first=$(.venv/bin/python -c "import segctl; print(segctl.CPU_PROFILE)")
for profile in ${SEGCTL_WARM_PROFILES:-}; do
  [ "$profile" = "$first" ] && continue  # the warm above compiles it: two into one folder race on numba's index
  SEGCTL_CPU_PROFILE="$profile" .venv/bin/python -m segctl.warm >/dev/null &
  warms+=("$!")
done
install -e ".[dev]"
for warm in "${warms[@]}"; do
  wait "$warm" || { echo "setup failed: the kernels did not compile (python -m segctl.warm)" >&2; exit 1; }
done
