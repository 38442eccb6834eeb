"""A train-ac run: Algorithm 1 (Algorithm 3 with an encoder), with checkpoints and resume."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import TrainAcConfig, load_config, validate_config
from segctl.encoder import load_encoder
from segctl.errors import InputError, RunFailed
from segctl.files import load_npz, path_exists, write_npz_atomic
from segctl.memory import Need, learner_needs
from segctl.progress import progress_bar, working
from segctl.rl.kernel.actor_critic import trace_window
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.learners import learner_for
from segctl.rl.policies.policy import save_policy
from segctl.rl.training import (
    Trainer,
    build_grid,
    check_extra_state,
    check_observation_layout,
    learner_settings,
)
from segctl.run_inputs import require_completed, usable_run
from segctl.runner import (
    Context,
    Plan,
    check_interrupt,
    opened_for_resume,
    refuse_completed,
)
from segctl.runs import Run
from segctl.sae.encoder_kernel import EncoderArrays

CHECKPOINT = "checkpoint.npz"


def save_checkpoint(path: Path, state: dict[str, np.ndarray]) -> None:
    """The checkpoint is always the old or the new one (one atomic write)."""
    write_npz_atomic(path, state)


def load_checkpoint(path: Path, features: int, config: TrainAcConfig) -> tuple[dict[str, Any], int]:
    """A checkpoint's arrays and its trial count, checked against the run's feature count and learner."""
    if not path_exists(path):
        raise InputError(f"no checkpoint in {path.parent}: nothing to resume")
    state = load_npz(path, "checkpoint")
    try:
        meta = json.loads(str(state["meta"]))
        done = meta["trials_done"]
        evaluations = [(int(t), bool(b), float(r)) for t, b, r in meta["evaluations"]]
        shapes_ok = all(np.asarray(state[k]).shape == (features,) and np.asarray(state[k]).dtype == np.float64
                        for k in ("actor", "critic"))
        rng_ok = isinstance(meta["rng"], dict) and "state" in meta["rng"]
        float(meta["learning_seconds"])
    except (KeyError, TypeError, ValueError, json.JSONDecodeError, RecursionError) as error:
        raise InputError(f"checkpoint {path} is damaged ({type(error).__name__}: {error})") from None
    if not shapes_ok or not rng_ok or not isinstance(done, int) or not 0 <= done <= 10_000_000:
        raise InputError(f"checkpoint {path} does not match the run ({features} features)")
    if not all(np.isfinite(state[k]).all() for k in ("actor", "critic")) or len(evaluations) > done:
        raise InputError(f"checkpoint {path} is damaged (non-finite weights or inconsistent evaluations)")
    try:
        check_extra_state(state, config)
    except ValueError as error:
        raise InputError(f"checkpoint {path} does not match the run: {error}") from None
    return state, done


def prepare(
    context: Context,
    config_path: Path | None = None,
    overrides: list[str] | None = None,
    seed: int | None = None,
    resume: str | None = None,
    encoder: str | None = None,
    preset: dict[str, Any] | None = None,
) -> Plan:
    """A new run (Algorithm 1, Algorithm 3 with `encoder`) or the continuation of `resume`.

    `preset` is an already-read preset (the sweep's base), used instead of `config_path`.
    """
    if resume is not None:
        if encoder is not None:
            raise InputError("--resume continues with the encoder the run was started with; drop --encoder")
        return _prepare_resume(context, resume, config_path, overrides, seed)
    config = load_config(TrainAcConfig, config_path, overrides, seed, preset)
    _check_layout(config, on_code=encoder is not None)
    parents: list[str] = []
    arrays, ranges, encoder_run = None, None, None
    if encoder is not None:
        model_run = usable_run(context.root, encoder, "train-sae")
        require_completed(model_run)
        arrays, ranges = load_encoder(model_run, config)
        parents, encoder_run = [model_run.id], model_run.id
    elif config.features.ranges == "auto":  # auto widths follow the given ranges; auto ranges need stored codes
        raise InputError("features.ranges = 'auto' needs --encoder <train-sae run>")
    _check_grid(config, ranges)
    function = partial(run_train_ac, encoder=arrays, code_ranges=ranges, encoder_run=encoder_run)
    return Plan("train-ac", config, function, parents=parents, needs=_needs(config))


def _prepare_resume(context: Context, reference: str, config_path: Path | None, overrides: list[str] | None,
                    seed: int | None) -> Plan:
    """Everything a resume reads is loaded and checked while holding the run's lock, before it changes."""
    with opened_for_resume(context.root, reference, "train-ac") as (run, lock, info):
        stored = validate_config(TrainAcConfig, run.config())
        config = stored
        if config_path is not None or overrides or seed is not None:
            # without --config the overrides apply to the run's own config; without --seed, its seed
            requested = load_config(TrainAcConfig, config_path, overrides, stored.seed if seed is None else seed,
                                    preset=None if config_path is not None else run.config())
            if requested.model_copy(update={"trials": stored.trials}).model_dump(mode="json") != stored.model_dump(mode="json"):
                raise InputError(f"--resume {run.id}: the config differs from the run's; a resume takes the run's own "
                                 "config and may only raise `trials`")
            config = requested
        parents = info.get("parents", [])
        arrays, ranges, encoder_run = None, None, None
        if parents:
            model_run = usable_run(context.root, parents[0], "train-sae")
            arrays, ranges = load_encoder(model_run, config)
            encoder_run = model_run.id
        grid = _check_grid(config, ranges)
        checkpoint, done = load_checkpoint(run.artifact(CHECKPOINT), grid.size, config)
        if config.trials < done:
            raise InputError(f"--resume {run.id}: trials = {config.trials} is fewer than the {done} it has done")
        if config.trials == done:
            refuse_completed(run, info, f"--set trials=N with N > {done} extends it")
        records = len(run.metrics())
        if records < done:
            raise InputError(f"run {run.id}: metrics.jsonl holds {records} readable records but the checkpoint is at "
                             f"trial {done}; resuming would lose them")
        function = partial(run_train_ac, checkpoint=checkpoint, encoder=arrays, code_ranges=ranges, encoder_run=encoder_run)
        return Plan("train-ac", config, function, parents=parents, needs=_needs(config), resume=run, lock=lock)


def _needs(config: TrainAcConfig) -> list[Need]:
    steps = int(round(config.trial.duration / config.trial.sample_time))
    learning, dims = config.learning, len(config.features.counts)
    window = trace_window(learning.trace_decay, learning.discount, learning.trace_tolerance)
    learner = learner_for(learning.algorithm)
    return learner_needs(
        config.features.size, steps, config.trials,
        replay_capacity=config.replay.capacity if config.replay.updates else 0, dims=dims, trace_window=window,
        active_features=min(config.features.active, max(config.features.counts)) ** dims,
    ) + (learner.memory(config) if learner.memory is not None else [])


def _check_layout(config: TrainAcConfig, on_code: bool) -> None:
    """The observation layout, and on a code what the learner cannot run there (before a run exists)."""
    try:
        check_observation_layout(config, on_code)
        check_on_code = learner_for(config.learning.algorithm).check_on_code
        if on_code and check_on_code is not None:
            check_on_code(config)
    except ValueError as error:
        raise InputError(str(error)) from None


def _check_grid(config: TrainAcConfig, ranges: list[tuple[float, float]] | None) -> RbfGrid:
    """Build the grid before claiming a run, so layout errors exit 2 with nothing written."""
    try:
        return build_grid(config, ranges)
    except ValueError as error:
        raise InputError(str(error)) from None


def run_train_ac(
    config: TrainAcConfig,
    run: Run,
    checkpoint: dict[str, Any] | None = None,
    encoder: EncoderArrays | None = None,
    code_ranges: list[tuple[float, float]] | None = None,
    encoder_run: str | None = None,
) -> dict[str, Any]:
    grid = build_grid(config, code_ranges)
    settings = learner_settings(config, encoder, grid)
    with working("loading the compiled kernels (a fresh checkout without `python -m segctl.warm` compiles them: "
                 "half a minute or more)"):
        trainer = Trainer(config, settings)
    checkpoint_path = run.artifact(CHECKPOINT)
    if checkpoint is not None:
        trainer.restore(checkpoint)
        run.keep_metrics(trainer.trials_done)  # one line per trial; later ones are rerun
    with progress_bar("train-ac", config.trials) as advance:
        advance(steps=trainer.trials_done)
        while trainer.trials_done < config.trials:
            check_interrupt()
            try:
                record = trainer.next_trial()
            except FloatingPointError as error:
                raise RunFailed(f"{error}; the last good checkpoint is kept in {checkpoint_path}") from None
            run.log_metrics(record, durable=False)  # fsynced with each checkpoint: one fsync per trial cost more than a trial
            status = f"return {record['return']:8.1f}"
            if "greedy_return" in record:
                status += f"  greedy {record['greedy_return']:8.1f} {'balanced' if record['greedy_balanced'] else 'fell'}"
            advance(status=status)
            if trainer.trials_done % config.checkpoint_every == 0:
                run.sync_metrics()  # the checkpoint never counts more trials than the disk holds lines
                save_checkpoint(checkpoint_path, trainer.state())
    run.sync_metrics()
    save_checkpoint(checkpoint_path, trainer.state())
    save_policy(run.artifact("policy.npz"),
                trainer.policy({"run": run.id, "encoder_run": encoder_run, "trials": trainer.trials_done}))
    if trainer.last_greedy is not None:
        greedy = trainer.last_greedy
        write_npz_atomic(run.artifact("final_greedy.npz"),
                         {"states": greedy.states, "inputs": greedy.inputs, "rewards": greedy.rewards})
    return trainer.summary()
