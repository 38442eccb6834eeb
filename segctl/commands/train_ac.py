"""`segctl train-ac`: Algorithm 1 (Algorithm 3 with an encoder), with checkpoints and resume."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import TrainAcConfig
from segctl.errors import InputError, RunFailed
from segctl.progress import progress_bar
from segctl.rl.encoder_kernel import EncoderArrays
from segctl.rl.policy import save_policy
from segctl.rl.training import Trainer, build_grid, learner_settings
from segctl.runs import Run

CHECKPOINT = "checkpoint.npz"


def save_checkpoint(path: Path, state: dict[str, np.ndarray]) -> None:
    """Write the checkpoint to a temp file and rename it: it is always the old or the new one."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        np.savez(handle, **state)
        handle.flush()
        os.fsync(handle.fileno())
    tmp.replace(path)


def load_checkpoint(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError(f"no checkpoint in {path.parent}: nothing to resume")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (ValueError, OSError, EOFError) as error:
        raise InputError(f"checkpoint {path} is unreadable: {error}") from None


def load_encoder(model_run: Run, config: TrainAcConfig) -> tuple[EncoderArrays, list[tuple[float, float]] | None]:
    """The frozen encoder of a completed train-sae run, checked against the learner's grid."""
    from segctl.sae.model import load_model

    model, description = load_model(model_run.path)
    if model.layers[0] != 4:
        raise InputError(f"encoder {model_run.id} takes {model.layers[0]} inputs; the segway state has 4")
    dims = len(config.features.counts)
    if model.code_size != dims:
        raise InputError(
            f"encoder {model_run.id} has a {model.code_size}-D code but features.counts has {dims} entries"
        )
    stored = description.get("code_ranges")
    ranges = [(float(r["p01"]), float(r["p99"])) for r in stored] if stored else None
    if config.features.ranges == "auto" and not ranges:
        raise InputError(f"features.ranges = 'auto' but encoder {model_run.id} stored no code ranges")
    return model.encoder_arrays(), ranges


def run_train_ac(
    config: TrainAcConfig,
    run: Run,
    resume: bool = False,
    encoder: EncoderArrays | None = None,
    code_ranges: list[tuple[float, float]] | None = None,
    encoder_run: str | None = None,
) -> dict[str, Any]:
    grid = build_grid(config, code_ranges)
    settings = learner_settings(config, encoder, grid)
    trainer = Trainer(config, settings)
    checkpoint_path = run.artifact(CHECKPOINT)
    if resume:
        trainer.restore(load_checkpoint(checkpoint_path))
        run.keep_metrics(trainer.trials_done)  # one line per trial; later ones are rerun
    with progress_bar("train-ac", config.trials) as advance:
        advance(steps=trainer.trials_done)
        while trainer.trials_done < config.trials:
            try:
                record = trainer.next_trial()
            except FloatingPointError as error:
                raise RunFailed(f"{error}; the last good checkpoint is kept in {checkpoint_path}") from None
            run.log_metrics(record)
            status = f"return {record['return']:8.1f}"
            if "greedy_return" in record:
                status += f"  greedy {record['greedy_return']:8.1f} {'balanced' if record['greedy_balanced'] else 'fell'}"
            advance(status=status)
            if trainer.trials_done % config.checkpoint_every == 0:
                save_checkpoint(checkpoint_path, trainer.state())
    save_checkpoint(checkpoint_path, trainer.state())
    encoder = encoder or EncoderArrays.none()
    save_policy(
        run.artifact("policy.npz"), grid, trainer.learner.actor, trainer.learner.critic,
        config.observed, config.segway.max_input, encoder,
        {"run": run.id, "encoder_run": encoder_run, "trials": trainer.trials_done},
    )
    if trainer.last_greedy is not None:
        greedy = trainer.last_greedy
        np.savez(run.artifact("final_greedy.npz"), states=greedy.states, inputs=greedy.inputs, rewards=greedy.rewards)
    return trainer.summary()
