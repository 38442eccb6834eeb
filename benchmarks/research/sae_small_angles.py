"""Issue 24: does the learner's code keep the link angle where it is small?

    .venv/bin/python benchmarks/research/sae_small_angles.py

Collects collect-wide.toml (training) and collect-chirp.toml (validation, thesis Section 4.2)
through the real CLI, trains sae-wide.toml as shipped and as it was before the asinh transform
(plain standardisation, alpha weight 1, 40 fine-tuning iterations), and reports per variable the
R^2 and rms error on both data sets beside PCA-3's (fitted on the training data), the total
standardised error against PCA-3's, and the training time. Writes
benchmarks/results/sae_small_angles.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO, newest, segctl  # noqa: E402

VARIANTS = {
    "sae-wide.toml (asinh transform, alpha weight 4, 80 iterations)": [],
    "before issue 24 (no transform, alpha weight 1, 40 iterations)": [
        "input_transform=\"none\"", "variable_weights=[1.0, 0.01, 1.0, 1.0]", "finetune.iterations=40"],
}
TARGETS = "chirp alpha R^2 >= 0.99, chirp beta_dot R^2 >= 0.99, chirp error <= PCA-3's / 2, training alpha R^2 >= 0.999, <= 60 s"


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    runs = Path(tempfile.mkdtemp(prefix="segctl-small-angles-")) / "runs"
    segctl(runs, "collect", "--config", str(REPO / "configs" / "collect-wide.toml"))
    wide = newest(runs, "collect").name
    segctl(runs, "collect", "--config", str(REPO / "configs" / "collect-chirp.toml"))
    chirp = newest(runs, "collect").name
    results = {"targets": TARGETS, "variants": {}}
    for name, overrides in VARIANTS.items():
        args = [a for o in overrides for a in ("--set", o)]
        segctl(runs, "train-sae", "--data", wide, "--validation", chirp, "--config",
               str(REPO / "configs" / "sae-wide.toml"), *args)
        summary = json.loads((newest(runs, "train-sae") / "summary.json").read_text())
        row = {
            "train_r2": {v: d["r2"] for v, d in summary["per_variable"].items()},
            "pca3_train_r2": {v: d["r2"] for v, d in summary["pca3_train_per_variable"].items()},
            "chirp_r2": {v: d["r2"] for v, d in summary["validation_per_variable"].items()},
            "chirp_rms": {v: d["rms"] for v, d in summary["validation_per_variable"].items()},
            "pca3_chirp_r2": {v: d["r2"] for v, d in summary["pca3_validation_per_variable"].items()},
            "pca3_chirp_rms": {v: d["rms"] for v, d in summary["pca3_validation_per_variable"].items()},
            "chirp_mse": summary["validation_mse"], "pca3_chirp_mse": summary["pca3_validation_mse"],
            "chirp_error_against_pca3": summary["validation_mse"] / summary["pca3_validation_mse"],
            "seconds": summary["seconds"], "run": newest(runs, "train-sae").name,
        }
        results["variants"][name] = row
        fmt = lambda d: ", ".join(f"{v} {x:.4f}" for v, x in d.items())  # noqa: E731
        print(f"{name}: {row['seconds']:.1f} s\n  training R^2: {fmt(row['train_r2'])}\n  chirp R^2: {fmt(row['chirp_r2'])}"
              f"\n  PCA-3 chirp R^2: {fmt(row['pca3_chirp_r2'])}\n  chirp error {row['chirp_mse']:.3g} = "
              f"{row['chirp_error_against_pca3']:.3g} x PCA-3's ({row['pca3_chirp_mse']:.3g})", flush=True)
    out = REPO / "benchmarks" / "results" / "sae_small_angles.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out}; the runs are in {runs}")


if __name__ == "__main__":
    sys.exit(main())
