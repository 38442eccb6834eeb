#!/usr/bin/env bash
# The main job: the whole segctl pipeline at a quick scale, in a fresh run store.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SEGCTL_RUNS_DIR="${SEGCTL_RUNS_DIR:-runs}"
segctl() { .venv/bin/segctl "$@"; }

segctl collect --config configs/collect.toml
segctl collect --config configs/collect-chirp.toml
segctl runs list --limit 10
