"""`segctl evaluate <train-sae run> --data <collect run>`: reconstruction on other data (Section 4.2)
and what the code keeps of each physical variable."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import SaeConfig, SaeEvaluateConfig, validate_config
from segctl.data import training_states
from segctl.errors import InputError
from segctl.files import path_exists, write_npy_atomic
from segctl.runs import Run
from segctl.sae.metrics import Pca, Standardiser, probe_r2, reconstruction_summary
from segctl.sae.model import StackedAutoencoder, load_model


def load_inputs(model_run: Run, data_path: Path, max_bytes: float) -> tuple[StackedAutoencoder, np.ndarray, np.ndarray]:
    """The model, the data to evaluate on and the model's training data (InputError if unusable)."""
    model, description = load_model(model_run.path)
    sae_config = validate_config(SaeConfig, model_run.config())
    return model, training_states(data_path, None, max_bytes), _training_states_of(model_run, description, sae_config, max_bytes)


def run_evaluate_sae(
    config: SaeEvaluateConfig, run: Run, model: StackedAutoencoder, states: np.ndarray, train_states: np.ndarray
) -> dict[str, Any]:
    standardiser = Standardiser.fit(train_states)
    pca = Pca.fit(train_states)
    figures = reconstruction_summary(model, pca, states, standardiser, "data")
    codes = model.encode(states)
    train_codes = model.encode(train_states)
    summary: dict[str, Any] = {
        "mse": figures["data_mse"],
        "pca3_mse": figures["pca3_data_mse"],
        "per_variable": figures["data_per_variable"],
        "pca3_per_variable": figures["pca3_data_per_variable"],
        "probe_r2": probe_r2(train_codes, train_states, codes, states, config.probe_degree),
        "samples": len(states),
    }
    write_npy_atomic(run.artifact("codes.npy"), codes)
    write_npy_atomic(run.artifact("reconstruction.npy"), model.reconstruct(states))
    run.log_metrics({"mse": summary["mse"], "pca3_mse": summary["pca3_mse"], **{f"probe_r2_{k}": v for k, v in summary["probe_r2"].items()}})
    return summary


def _training_states_of(model_run: Run, description: dict[str, Any], config: SaeConfig, max_bytes: float) -> np.ndarray:
    """The data the model was trained on (recorded in model.json), for the baseline and the probe."""
    path = description.get("training_data")
    if not isinstance(path, str) or not path_exists(Path(path)):
        raise InputError(f"the training data of {model_run.id} ({str(path)[:200]}) is gone: the PCA baseline and probe need it")
    return training_states(Path(path), config.max_samples, max_bytes)
