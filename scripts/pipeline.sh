#!/usr/bin/env bash
# The main job: the whole segctl pipeline at a quick scale (a few minutes on 2 cores).
#   collect -> train-sae -> train-ac: the thesis's Algorithms 1 and 3 beside segctl's model-based
#   actor-critic (mbac) on every task and on the code -> evaluate -> report (its first section compares them)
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

echo "== 3. the thesis's actor-critic on the physical state (Algorithm 1) and on the code (Algorithm 3)"
segctl train-ac --config configs/ac-link.toml;        link=$(last train-ac)
segctl evaluate "$link"
segctl train-ac --config configs/ac-link-wheel.toml;  link_wheel=$(last train-ac)
segctl evaluate "$link_wheel"
segctl train-ac --config configs/drl.toml --encoder "$encoder";  drl=$(last train-ac)
segctl evaluate "$drl"

echo "== 4. segctl's model-based actor-critic (mbac): the same tasks in a few real trials each"
segctl train-ac --config configs/mbac-link-wheel.toml --set trials=8;    mbac_link_wheel=$(last train-ac)
segctl evaluate "$mbac_link_wheel" --horizon 60
segctl train-ac --config configs/mbac-full.toml --set trials=10;         mbac_full=$(last train-ac)
segctl evaluate "$mbac_full" --horizon 60
segctl train-ac --config configs/mbac-link-memory.toml --set trials=10;  mbac_link=$(last train-ac)
segctl evaluate "$mbac_link" --horizon 60
segctl train-ac --config configs/drl-mbac.toml --encoder "$encoder" --set trials=10;  mbac_code=$(last train-ac)
segctl evaluate "$mbac_code" --horizon 60

echo "== 5. the report: every run above on one page, the learners compared first"
segctl runs list --limit 20
page=$(segctl report "$link" "$link_wheel" "$drl" "$mbac_link_wheel" "$mbac_full" "$mbac_link" "$mbac_code" \
  "$train_data" "$chirp_data" "$wide_data" "$(ls -1 "$SEGCTL_RUNS_DIR/train-sae" | tail -n 2 | head -n 1)" "$encoder" \
  $(ls -1 "$SEGCTL_RUNS_DIR/evaluate" | tail -n 8))
echo "report: $page"
