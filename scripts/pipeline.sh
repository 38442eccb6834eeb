#!/usr/bin/env bash
# The main job: the whole segctl pipeline at a quick scale (a few minutes on 2 cores).
#   collect -> train-sae -> train-ac (with and without the encoder; ac and mlac) -> evaluate -> report
# Runs go to $SEGCTL_RUNS_DIR (default ./runs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SEGCTL_RUNS_DIR="${SEGCTL_RUNS_DIR:-runs}"
segctl() { .venv/bin/segctl "$@"; }
last() { ls -1 "$SEGCTL_RUNS_DIR/$1" | tail -n 1; }

echo "== 1. data: feedback-controlled training and chirp validation data, wide coverage data"
segctl collect --config configs/collect.toml;        train_data=$(last collect)
segctl collect --config configs/collect-chirp.toml;  chirp_data=$(last collect)
segctl collect --config configs/collect-wide.toml;   wide_data=$(last collect)

echo "== 2. stacked auto-encoders (Algorithm 2)"
segctl train-sae --data "$train_data" --validation "$chirp_data" --config configs/sae.toml
segctl train-sae --data "$wide_data" --validation "$chirp_data" --config configs/sae-wide.toml;  encoder=$(last train-sae)
segctl evaluate "$encoder" --data "$chirp_data"

echo "== 3. actor-critic on the physical state (Algorithm 1) and on the code (Algorithm 3)"
segctl train-ac --config configs/ac-link.toml;        link=$(last train-ac)
segctl evaluate "$link"
segctl train-ac --config configs/ac-link-wheel.toml;  link_wheel=$(last train-ac)
segctl evaluate "$link_wheel"
segctl train-ac --config configs/drl.toml --encoder "$encoder";  drl=$(last train-ac)
segctl evaluate "$drl"
echo "   ... and the model-learning actor-critic with replay on link + wheel (balances in about 50 trials)"
segctl train-ac --config configs/mlac-link-wheel.toml --set trials=100;  mlac=$(last train-ac)
segctl evaluate "$mlac"

echo "== 4. the report: every run above on one page"
segctl runs list --limit 20
page=$(segctl report "$train_data" "$chirp_data" "$wide_data" "$(ls -1 "$SEGCTL_RUNS_DIR/train-sae" | tail -n 2 | head -n 1)" "$encoder" \
  "$link" "$link_wheel" "$drl" "$mlac" $(ls -1 "$SEGCTL_RUNS_DIR/evaluate" | tail -n 5))
echo "report: $page"
