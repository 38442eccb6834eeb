"""`segctl train-sae`: Algorithm 2 on collected data, validated on other collected data."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import SaeConfig
from segctl.errors import RunFailed
from segctl.progress import progress_bar
from segctl.runs import Run
from segctl.sae.metrics import Pca, Standardiser, code_ranges, reconstruction_figures
from segctl.sae.model import StackedAutoencoder, save_model
from segctl.sae.train import train_sae


def figures_for(model: StackedAutoencoder, pca: Pca, states: np.ndarray, standardiser: Standardiser, prefix: str) -> dict[str, Any]:
    ours = reconstruction_figures(states, model.reconstruct(states), standardiser)
    baseline = reconstruction_figures(states, pca.reconstruct(states), standardiser)
    return {
        f"{prefix}_mse": ours["mse"],
        f"{prefix}_per_variable": ours["per_variable"],
        f"pca3_{prefix}_mse": baseline["mse"],
        f"pca3_{prefix}_per_variable": baseline["per_variable"],
    }


def run_train_sae(
    config: SaeConfig, run: Run, train_states: np.ndarray, validation_states: np.ndarray | None, train_path: Path
) -> dict[str, Any]:
    total = sum(config.pretrain.iterations) + config.finetune.iterations
    started = time.perf_counter()
    with progress_bar("train-sae", total) as advance:

        def on_iteration(record: dict[str, Any]) -> None:
            run.log_metrics(record)
            advance(status=f"{record['phase']} {record['iteration']}  loss {record['loss']:.4g}")

        try:
            model = train_sae(train_states, config, on_iteration)
        except FloatingPointError as error:
            raise RunFailed(str(error)) from None
    seconds = time.perf_counter() - started
    standardiser = Standardiser.fit(train_states)
    pca = Pca.fit(train_states)
    codes = model.encode(train_states)
    ranges = code_ranges(codes)
    save_model(model, run.path, {"code_ranges": ranges, "training_data": str(Path(train_path).resolve())})
    summary: dict[str, Any] = figures_for(model, pca, train_states, standardiser, "train")
    summary["per_variable"] = summary.pop("train_per_variable")
    if validation_states is not None:
        summary.update(figures_for(model, pca, validation_states, standardiser, "validation"))
        np.save(run.artifact("validation_codes.npy"), model.encode(validation_states))
    else:
        summary["validation_mse"] = None
    summary["code_ranges"] = ranges
    summary["seconds"] = seconds
    summary["samples"] = len(train_states)
    np.save(run.artifact("train_codes.npy"), codes)
    return summary
