"""`segctl train-sae`: Algorithm 2 on collected data, validated on other collected data."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from segctl.config import SaeConfig
from segctl.errors import InputError, RunFailed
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


CHECKPOINT = "checkpoint.pt"
INPUTS = "inputs.json"


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """torch.save to a temp file, then rename: the checkpoint is always the old or the new one."""
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise InputError(f"no checkpoint in {path.parent}: nothing to resume")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # corrupt or hostile: refuse, run nothing
        raise InputError(f"checkpoint {path} is unreadable or not plain tensors ({type(error).__name__})") from None


def recorded_inputs(run: Run) -> tuple[Path, Path | None]:
    """The data files a train-sae run was started on (for --resume)."""
    try:
        inputs = json.loads(run.artifact(INPUTS).read_text())
    except (OSError, json.JSONDecodeError):
        raise InputError(f"run {run.id} has no readable {INPUTS}: cannot resume it") from None
    return Path(inputs["data"]), Path(inputs["validation"]) if inputs.get("validation") else None


def run_train_sae(
    config: SaeConfig,
    run: Run,
    train_states: np.ndarray,
    validation_states: np.ndarray | None,
    train_path: Path,
    validation_path: Path | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    total = sum(config.pretrain.iterations) + config.finetune.iterations
    checkpoint_path = run.artifact(CHECKPOINT)
    state = None
    if resume:
        state = load_checkpoint(checkpoint_path)
        run.keep_metrics(int(state["records"]))
    else:
        run.artifact(INPUTS).write_text(json.dumps(
            {"data": str(Path(train_path).resolve()), "validation": str(Path(validation_path).resolve()) if validation_path else None}))
    started = time.perf_counter()
    with progress_bar("train-sae", total) as advance:
        advance(steps=int(state["records"]) if state else 0)

        def on_iteration(record: dict[str, Any]) -> None:
            run.log_metrics(record)
            advance(status=f"{record['phase']} {record['iteration']}  loss {record['loss']:.4g}")

        try:
            model = train_sae(train_states, config, on_iteration, lambda c: save_checkpoint(checkpoint_path, c), state)
        except FloatingPointError as error:
            raise RunFailed(f"{error}; the last good checkpoint is kept in {checkpoint_path}") from None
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
