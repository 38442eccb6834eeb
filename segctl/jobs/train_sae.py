"""A train-sae run: Algorithm 2 on collected data, validated on other collected data."""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import SaeConfig, load_config, validate_config
from segctl.data import training_states
from segctl.errors import InputError, RunFailed
from segctl.files import (
    load_torch,
    path_exists,
    read_json,
    write_json_atomic,
    write_npy_atomic,
    write_torch_atomic,
)
from segctl.memory import autoencoder_needs
from segctl.progress import progress_bar
from segctl.run_inputs import data_file
from segctl.runner import Context, Plan, opened_for_resume, refuse_completed
from segctl.runs import Run


def against_pca3(mse: float, pca3_mse: float) -> str:
    """One line for the user: does the code carry over to the validation data better than a linear one?"""
    if mse <= pca3_mse:
        return f"{pca3_mse / max(mse, 1e-300):.3g}x below PCA-3's validation error"
    return (f"{mse / max(pca3_mse, 1e-300):.3g}x PCA-3's validation error: the code learned from these data does not "
            "carry over to the validation data (docs/sae.md)")


CHECKPOINT = "checkpoint.pt"
INPUTS = "inputs.json"


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """The checkpoint is always the old or the new one (one atomic write)."""
    write_torch_atomic(path, state)


def load_checkpoint(path: Path) -> dict[str, Any]:
    if not path_exists(path):
        raise InputError(f"no checkpoint in {path.parent}: nothing to resume")
    state = load_torch(path, "checkpoint")
    records = state.get("records") if isinstance(state, dict) else None
    if not isinstance(records, int) or isinstance(records, bool) or records < 0 or "model" not in state:
        raise InputError(f"checkpoint {path} is damaged: it is not a segctl train-sae checkpoint")
    return state


def recorded_inputs(run: Run) -> tuple[Path, Path | None]:
    """The data files a train-sae run was started on (for --resume)."""
    inputs = read_json(run.artifact(INPUTS), f"{INPUTS} of run {run.id}:")
    data, validation = inputs.get("data"), inputs.get("validation")
    if not isinstance(data, str) or not isinstance(validation, (str, type(None))):
        raise InputError(f"{INPUTS} of run {run.id} is damaged: cannot resume it")
    return Path(data), Path(validation) if validation else None


def prepare(
    context: Context,
    data: str | None = None,
    validation: str | None = None,
    config_path: Path | None = None,
    overrides: list[str] | None = None,
    seed: int | None = None,
    resume: str | None = None,
    preset: dict[str, Any] | None = None,
) -> Plan:
    """A new auto-encoder run on collected data, or the continuation of `resume` (`preset`: a read preset)."""
    if resume is not None:
        if config_path is not None or overrides or seed is not None or data or validation:
            raise InputError(f"--resume {resume} takes the run's own config and data; drop the other options")
        with opened_for_resume(context.root, resume, "train-sae") as (run, lock, info):
            refuse_completed(run, info)
            config = validate_config(SaeConfig, run.config())
            train_path, validation_path = recorded_inputs(run)
            checkpoint = load_checkpoint(run.artifact(CHECKPOINT))
            if len(run.metrics()) < checkpoint["records"]:
                raise InputError(f"run {run.id}: metrics.jsonl holds fewer records than its checkpoint; resuming would lose them")
            plan = _plan(context, config, train_path, validation_path, info.get("parents", []), checkpoint)
            plan.resume, plan.lock = run, lock
            return plan
    if data is None:
        raise InputError("train-sae needs --data <collect run>")
    config = load_config(SaeConfig, config_path, overrides, seed, preset)
    train_path, train_parent = data_file(context.root, data)
    validation_path, validation_parent = data_file(context.root, validation) if validation else (None, None)
    parents = list(dict.fromkeys(p for p in (train_parent, validation_parent) if p))  # once, if both are one run
    return _plan(context, config, train_path, validation_path, parents, None)


def _plan(context: Context, config: SaeConfig, train_path: Path, validation_path: Path | None, parents: list[str],
          checkpoint: dict[str, Any] | None) -> Plan:
    """Check the device, read and check the data (within the memory budget), estimate the training's memory."""
    from segctl.sae.train import choose_device

    try:
        choose_device(config.device)  # before a run exists: a missing CUDA device writes nothing
    except ValueError as error:
        raise InputError(str(error)) from None
    train_states = training_states(train_path, config.max_samples, context.memory_budget)
    validation_states = (training_states(validation_path, config.max_samples, context.memory_budget)
                         if validation_path else None)
    rows = len(train_states)
    batch = rows if config.batch_size == "full" else min(config.batch_size, rows)
    chunk = min(config.chunk_size or batch, batch)
    needs = autoencoder_needs(config.layers, rows, chunk, 4 if config.dtype == "float32" else 8)
    function = partial(run_train_sae, train_states=train_states, validation_states=validation_states,
                       train_path=train_path, validation_path=validation_path, checkpoint=checkpoint)
    return Plan("train-sae", config, function, parents=parents, needs=needs)


def run_train_sae(
    config: SaeConfig,
    run: Run,
    train_states: np.ndarray,
    validation_states: np.ndarray | None,
    train_path: Path,
    validation_path: Path | None = None,
    checkpoint: dict[str, Any] | None = None,
) -> dict[str, Any]:
    from segctl.sae.metrics import (
        Pca,
        Standardiser,
        code_ranges,
        reconstruction_summary,
    )
    from segctl.sae.model import save_model
    from segctl.sae.train import train_sae

    total = sum(config.pretrain.iterations) + config.finetune.iterations
    checkpoint_path = run.artifact(CHECKPOINT)
    state = checkpoint
    if state is not None:
        run.keep_metrics(int(state["records"]))
    else:
        write_json_atomic(run.artifact(INPUTS), {
            "data": str(Path(train_path).resolve()),
            "validation": str(Path(validation_path).resolve()) if validation_path else None})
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
    save_model(model, run.path, {"code_ranges": ranges, "training_data": str(Path(train_path).resolve()),
                                 "validation_data": str(Path(validation_path).resolve()) if validation_path else None})
    summary: dict[str, Any] = reconstruction_summary(model, pca, train_states, standardiser, "train")
    summary["per_variable"] = summary.pop("train_per_variable")
    if validation_states is not None:
        summary.update(reconstruction_summary(model, pca, validation_states, standardiser, "validation"))
        summary["validation_against_pca3"] = against_pca3(summary["validation_mse"], summary["pca3_validation_mse"])
        write_npy_atomic(run.artifact("validation_codes.npy"), model.encode(validation_states))
    else:
        summary["validation_mse"] = None
    summary["code_ranges"] = ranges
    summary["seconds"] = seconds
    summary["samples"] = len(train_states)
    write_npy_atomic(run.artifact("train_codes.npy"), codes)
    return summary
