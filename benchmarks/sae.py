"""Stacked auto-encoder targets (issue 4): time, memory and reconstruction against PCA-3.

    .venv/bin/python benchmarks/sae.py            # sae.toml on collect-wide and on collect data
    .venv/bin/python benchmarks/sae.py --thesis   # also sae-thesis.toml (minutes)
    .venv/bin/python benchmarks/sae.py --thesis --baseline   # and the whole preset on autograd's gradient (15 min)

Each preset runs through the real CLI in a temporary store; peak memory is the child's
maximum resident set size.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO, newest, segctl  # noqa: E402


def train(runs: Path, preset: str, data: str, validation: str, overrides: tuple[str, ...] = ()) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    started = time.perf_counter()
    settings = [argument for override in overrides for argument in ("--set", override)]
    segctl(runs, "train-sae", "--data", data, "--validation", validation, "--config", str(REPO / "configs" / preset), *settings)
    wall = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    run = newest(runs, "train-sae")
    summary = json.loads((run / "summary.json").read_text())
    last = json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])
    return {
        "preset": preset, "overrides": list(overrides), "final_loss": last["loss"],
        "wall_seconds": wall, "training_seconds": summary["seconds"],
        "peak_rss_mb": max(peak, before) / 1024,
        "train_mse": summary["train_mse"], "pca3_train_mse": summary["pca3_train_mse"],
        "validation_mse": summary["validation_mse"], "pca3_validation_mse": summary["pca3_validation_mse"],
        "alpha_r2_train": summary["per_variable"]["alpha"]["r2"],
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--thesis", action="store_true")
    parser.add_argument("--baseline", action="store_true", help="with --thesis: the whole preset with gradient = 'autograd' too")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as folder:
        runs = Path(folder)
        for preset in ("collect.toml", "collect-chirp.toml", "collect-wide.toml"):
            segctl(runs, "collect", "--config", str(REPO / "configs" / preset))
        train_data, chirp, wide = (p.name for p in sorted((runs / "collect").iterdir()))
        results.append({"data": "collect-wide", **train(runs, "sae.toml", wide, chirp)})
        results.append({"data": "collect", **train(runs, "sae.toml", train_data, chirp)})
        if args.thesis:
            # the written-out gradient against autograd's on a short run, then the whole preset
            short = ("pretrain.iterations=[3,3]", "finetune.iterations=3")
            eager = train(runs, "sae-thesis.toml", train_data, chirp, (*short, "gradient='autograd'"))
            manual = train(runs, "sae-thesis.toml", train_data, chirp, (*short, "gradient='manual'"))
            results += [{"data": "collect", **eager}, {"data": "collect", **manual}]
            equality = abs(manual["final_loss"] - eager["final_loss"]) / abs(eager["final_loss"])
            print(f"sae-thesis, 3/3/3 iterations: final loss {manual['final_loss']:.7g} (manual) against "
                  f"{eager['final_loss']:.7g} (autograd), relative difference {equality:.1e}; "
                  f"{manual['training_seconds']:.1f} s against {eager['training_seconds']:.1f} s")
            results.append({"data": "collect", **train(runs, "sae-thesis.toml", train_data, chirp)})
            if args.baseline:
                results.append({"data": "collect", **train(runs, "sae-thesis.toml", train_data, chirp, ("gradient='autograd'",))})
                whole, eager_whole = results[-2], results[-1]
                print(f"sae-thesis whole: {whole['training_seconds']:.1f} s against {eager_whole['training_seconds']:.1f} s on autograd "
                      f"({eager_whole['training_seconds'] / whole['training_seconds']:.2f}x); final loss {whole['final_loss']:.7g} "
                      f"against {eager_whole['final_loss']:.7g}")
    for r in results:
        print(f"{r['preset']:16s} {' '.join(r['overrides'])} on {r['data']:12s}: {r['training_seconds']:6.1f} s training ({r['wall_seconds']:.1f} s command), "
              f"peak {r['peak_rss_mb']:.0f} MB; train mse {r['train_mse']:.3g} (PCA-3 {r['pca3_train_mse']:.3g}), "
              f"chirp mse {r['validation_mse']:.3g} (PCA-3 {r['pca3_validation_mse']:.3g}), alpha R2 {r['alpha_r2_train']:.4f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
