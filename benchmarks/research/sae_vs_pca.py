"""Can a fast auto-encoder trained on collect.toml's 20 s beat PCA-3 on the chirp? (issue 15)

    .venv/bin/python benchmarks/research/sae_vs_pca.py          # every attempt (a few minutes)

Trains each attempt on collect.toml's data and scores it on collect-chirp.toml's (MSE in the
training data's standardised units, as train-sae reports it; link-angle R^2 on both), beside
PCA-3 fitted on the same training data. Also prints what bounds the answer: the chirp's own
PCA-3 (the best any 3-D linear code could do on it) and how much of the training data lies
along the chirp's weakest direction.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from segctl import cpu_profile as _cpu_profile  # noqa: F401  (first: its CPU profile is set before numpy loads)
import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from benchmarks.common import segctl  # noqa: E402

from segctl.config import SaeConfig, read_toml, validate_config
from segctl.data import training_states
from segctl.sae.metrics import Pca, Standardiser, reconstruction_figures

# label -> (overrides of sae.toml, whether the training data is mirrored: x and -x, the segway's symmetry)
ATTEMPTS: dict[str, tuple[dict[str, Any], bool]] = {
    "sae.toml (4-64-64-3, tanh, Adam)": ({}, False),
    "4-8-3 (less capacity)": ({"layers": [4, 8, 3], "pretrain": {"iterations": [3, 3]}}, False),
    "linear path at PCA-3 + network": ({"linear_path": True}, False),
    "linear path, weight decay 1e-3": ({"linear_path": True, "weight_decay": 1e-3}, False),
    "linear path, input noise 0.1": ({"linear_path": True, "input_noise": 0.1}, False),
    "mirrored data (x and -x)": ({}, True),
    "mirrored data, linear path": ({"linear_path": True}, True),
}


def merged(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    out = json.loads(json.dumps(base))
    for key, value in overrides.items():
        out[key] = {**out[key], **value} if isinstance(value, dict) else value
    return out


def scores(train: np.ndarray, chirp: np.ndarray, reconstruct: Any, standardiser: Standardiser) -> dict[str, float]:
    a = reconstruction_figures(train, reconstruct(train), standardiser)
    b = reconstruction_figures(chirp, reconstruct(chirp), standardiser)
    return {"train_mse": a["mse"], "chirp_mse": b["mse"], "alpha_r2_train": a["per_variable"]["alpha"]["r2"],
            "alpha_r2_chirp": b["per_variable"]["alpha"]["r2"]}


def kept_alpha_beta_code(train: np.ndarray, standardiser: Standardiser) -> Any:
    """The best linear 3-D code that keeps alpha and beta exactly: code = (alpha, beta, one combination of
    the velocities at the angle that fits the training data best), decoded by least squares."""
    z = standardiser(train)
    best = None
    for angle in np.linspace(0.0, np.pi, 361):
        encoder = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, np.cos(angle), np.sin(angle)]])
        codes = np.c_[z @ encoder.T, np.ones(len(z))]
        decoder = np.linalg.lstsq(codes, z, rcond=None)[0]
        error = np.mean((codes @ decoder - z) ** 2)
        if best is None or error < best[0]:
            best = (error, encoder, decoder)
    _, encoder, decoder = best

    def reconstruct(states: np.ndarray) -> np.ndarray:
        codes = np.c_[standardiser(states) @ encoder.T, np.ones(len(states))]
        return (codes @ decoder) * standardiser.scale + standardiser.mean

    return reconstruct


def low_frequency_code(standardiser: Standardiser) -> Any:
    """Not learned: the closed loop's low-frequency subspace from the model. With u = -K (x - [0, r, 0, r_dot]),
    x(s) = (sI - A_cl)^-1 b (K_beta + K_beta_dot s) r(s) = (M0 + M1 s + M2 s^2 + ...) r(s), so a slowly moving
    reference keeps the state near span(M0, M1, M2); the code is the projection onto it (standardised units)."""
    from segctl.config import CollectConfig
    from segctl.segway.control import discrete_lqr, discretise, linearise
    from segctl.segway.parameters import SegwayParameters

    collect = validate_config(CollectConfig, read_toml(REPO / "configs" / "collect.toml"))
    controller = collect.controller
    a, b = linearise(SegwayParameters())
    ad, bd = discretise(a, b, collect.sample_time)
    gain = np.ravel(discrete_lqr(ad, bd, np.diag(controller.state_weights), controller.input_weight))
    inverse = np.linalg.inv(a - np.outer(b, gain))
    powers = [np.linalg.matrix_power(inverse, k) for k in (1, 2, 3)]
    m0 = -powers[0] @ b * gain[1]
    m1 = -powers[1] @ b * gain[1] - powers[0] @ b * gain[3]
    m2 = -powers[2] @ b * gain[1] - powers[1] @ b * gain[3]
    basis = np.linalg.qr(np.column_stack([m0, m1, m2]) / standardiser.scale[:, None])[0]

    def reconstruct(states: np.ndarray) -> np.ndarray:
        origin = -standardiser.mean / standardiser.scale  # the subspace passes through the rest state
        z = standardiser(states) - origin
        return (z @ basis @ basis.T + origin) * standardiser.scale + standardiser.mean

    return reconstruct


def main() -> None:
    import torch

    from segctl.sae.train import train_sae

    parser = argparse.ArgumentParser()
    parser.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "sae_vs_pca.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        runs = Path(folder)
        for preset in ("collect.toml", "collect-chirp.toml"):
            segctl(runs, "collect", "--config", str(REPO / "configs" / preset))
        train_run, chirp_run = sorted((runs / "collect").iterdir())
        train, chirp = training_states(train_run / "data.h5"), training_states(chirp_run / "data.h5")
    standardiser = Standardiser.fit(train)
    rows = [{"attempt": "PCA-3 (fitted on the training data)", **scores(train, chirp, Pca.fit(train).reconstruct, standardiser),
             "seconds": 0.0},
            {"attempt": "linear code keeping alpha and beta", **scores(train, chirp, kept_alpha_beta_code(train, standardiser),
                                                                       standardiser), "seconds": 0.0},
            {"attempt": "closed loop's low-frequency subspace (from the model, not learned)",
             **scores(train, chirp, low_frequency_code(standardiser), standardiser), "seconds": 0.0}]
    z, zc = standardiser(train), standardiser(chirp)
    chirp_axes = np.linalg.svd(zc, full_matrices=False)[2]
    bounds = {
        "chirp_own_pca3_mse": float(np.mean((zc - zc @ chirp_axes[:3].T @ chirp_axes[:3]) ** 2)),
        "train_variance_along_chirp_weakest_axis": float(np.mean((z @ chirp_axes[3]) ** 2)),
        "train_smallest_variance": float(np.linalg.svd(z - z.mean(axis=0), compute_uv=False)[-1] ** 2 / len(z)),
    }
    base = read_toml(REPO / "configs" / "sae.toml")
    for label, (overrides, mirrored) in ATTEMPTS.items():
        config = validate_config(SaeConfig, merged(base, overrides))
        data = np.concatenate([train, -train]) if mirrored else train
        started = time.perf_counter()
        model = train_sae(data, config)
        rows.append({"attempt": label, **scores(train, chirp, model.reconstruct, standardiser),
                     "seconds": time.perf_counter() - started})
        r = rows[-1]
        print(f"{label:36s} {r['seconds']:5.1f} s  train {r['train_mse']:.4f}  chirp {r['chirp_mse']:.4f}  "
              f"alpha R2 {r['alpha_r2_train']:.4f} / {r['alpha_r2_chirp']:.4f}", flush=True)
    print(json.dumps(bounds, indent=2))
    args.json.write_text(json.dumps({"rows": rows, "bounds": bounds}, indent=2))
    print("\n| attempt | train MSE | chirp MSE | alpha R^2 train / chirp | seconds |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['attempt']} | {r['train_mse']:.4f} | {r['chirp_mse']:.4f} | {r['alpha_r2_train']:.4f} / "
              f"{r['alpha_r2_chirp']:.4f} | {r['seconds']:.0f} |")


if __name__ == "__main__":
    main()
