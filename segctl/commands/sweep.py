"""`segctl sweep`: a multi-objective search over a train-ac preset, on Optuna (thesis Chapter 6).

The sweep run supervises `workers` worker processes (segctl/sweep/workers.py) that
share one Optuna study: a journal file in the run directory, or `--storage URL` (a database
other machines join with `segctl sweep --join <study> --storage URL`). When the study holds
`trials` configurations, the Pareto front (the best one, for one objective) is rerun on the
hold-out seeds, which no configuration was chosen on; summary.json reports both with the
median, the IQM and 95 % bootstrap intervals, and trials.csv has one row per configuration.

Faults: a worker that dies has its configuration failed and queued again (never counted
twice, never lost) and is replaced; a whole machine that dies is noticed by its silent
heartbeat (database storages) and its configuration runs again elsewhere; workers end with
their sweep; rerunning the same command (or `--resume <run>`) continues a killed sweep from the
storage it was made on (another storage is refused); Ctrl-C stops the workers and ends it
interrupted. Storage outages are waited out for `storage_patience_seconds`.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import Any

from segctl.config import (
    Choices,
    SaeConfig,
    SweepConfig,
    TrainAcConfig,
    apply_overrides,
    load_config,
    read_toml,
    validate_config,
)
from segctl.errors import InputError
from segctl.files import path_exists, read_json, write_json_atomic
from segctl.run_inputs import data_file, require_completed, usable_run
from segctl.runner import Context, Plan, opened_for_resume, refuse_completed
from segctl.runs import Run, is_stale, iter_run_dirs, load_run_info
from segctl.sweep.results import (
    front,
    holdout_attr,
    sweep_summary,
    write_trials_csv,
)
from segctl.sweep.sampler import toml_value
from segctl.sweep.storage import (
    JOURNAL,
    load_study,
    open_storage,
    probe_storage,
    redacted,
    repair_journal,
    storage_spec,
)
from segctl.sweep.supervision import (
    gone_or_unclaimed,
    requeue_dead_trials,
    supervise,
    threads_per_worker,
)
from segctl.sweep.workers import (
    SEEDS_ATTR,
    WORKER_ATTR,
    WorkerSpec,
    run_seed,
)
from segctl.worker_pool import PoolStops, run_on_workers

STUDY_ATTR = "segctl_sweep"
MAX_WORKERS = 64


BASE = "base.json"
"""The base preset as the sweep read it: a resume runs on this, not on the preset file as it is now."""


def checked_base(config: SweepConfig, context: Context, base: dict[str, Any] | None = None) -> tuple[dict[str, Any], str | None]:
    """The base preset (read once, unless given), every space key checked against it, and the encoder run.

    Finally the base itself is prepared as the command would prepare it (nothing is run or
    written), so a base the command refuses (say `ranges = "auto"`, which needs an encoder)
    is one error now, not a failure of every configuration.
    """
    root = context.root
    base = read_toml(Path(config.base)) if base is None else base
    model = TrainAcConfig if config.command == "train-ac" else SaeConfig
    if "space" in base and "base" in base:
        raise InputError(f"base {config.base} is itself a sweep config; name a {config.command} preset")
    try:
        validate_config(model, apply_overrides(base, config.set))
    except InputError as error:
        raise InputError(f"base {config.base} (with the sweep's `set`): {error}") from None
    for key, dimension in config.space.items():
        values = dimension.choices if isinstance(dimension, Choices) else [dimension.low, dimension.high]
        for value in values:
            try:
                validate_config(model, apply_overrides(base, [*config.set, f"{key}={toml_value(value)}"]))
            except InputError as error:
                detail = str(error).removeprefix("invalid config:\n").replace("\n", "; ")
                raise InputError(f"space.{key} = {toml_value(value)[:60]} does not fit {config.base}: {detail}") from None
    for reference in (config.data, config.validation):  # a train-sae sweep's data, read once to check it
        if reference is not None:
            from segctl.data import read_states

            read_states(data_file(root, reference)[0])
    encoder_run = None
    if config.encoder is not None:
        model_run = usable_run(root, config.encoder, "train-sae")
        require_completed(model_run)
        encoder_run = model_run.id
    check_base_prepares(config, context, base, encoder_run)
    return base, encoder_run


def check_base_prepares(config: SweepConfig, context: Context, base: dict[str, Any], encoder_run: str | None) -> None:
    """InputError unless the command accepts the base with the sweep's `set` (it is prepared, not run)."""
    from segctl.jobs import train_ac, train_sae
    from segctl.memory import check_memory

    try:
        if config.command == "train-ac":
            plan = train_ac.prepare(context, None, list(config.set), None, encoder=encoder_run, preset=base)
        else:
            plan = train_sae.prepare(context, config.data, config.validation, None, list(config.set), None, preset=base)
        check_memory(plan.needs, context.memory_budget)  # the runner would refuse every configuration alike
    except InputError as error:
        raise InputError(f"{config.base} with the sweep's `set` is refused by {config.command}: {error}") from None


def prepare(
    context: Context,
    config_path: Path | None = None,
    overrides: list[str] | None = None,
    seed: int | None = None,
    workers: int = 1,
    storage: str | None = None,
    join: str | None = None,
    resume: str | None = None,
) -> Plan:
    """A new sweep, the continuation of a killed one, or (`join`) more workers for a study elsewhere."""
    if not 1 <= workers <= MAX_WORKERS:
        raise InputError(f"--workers must be 1 to {MAX_WORKERS}, got {workers}")
    if join is not None:
        if storage is None:
            raise InputError("--join needs --storage URL: the database that holds the study")
        if config_path is not None or overrides or resume:
            raise InputError("--join takes the study's own config; drop --config, --set and --resume")
        study = load_study(storage_spec(storage, None), join)  # probed first: a missing study writes nothing
        stored = study.user_attrs.get(STUDY_ATTR)
        if not isinstance(stored, dict):
            raise InputError(f"study {join!r} was not made by segctl sweep")
        config = validate_config(SweepConfig, stored["config"])
        function = partial(run_join, study=join, storage=storage, workers=workers, base=stored["base"],
                           encoder_run=stored.get("encoder_run"), context=context)
        return Plan("sweep", config, function, parents=[join])
    if resume is not None:
        with opened_for_resume(context.root, resume, "sweep") as (run, lock, info):
            refuse_completed(run, info)
            config = validate_config(SweepConfig, run.config())
            recorded = read_json(run.artifact("storage.json"), "storage.json") if path_exists(run.artifact("storage.json")) else {}
            check_same_storage(run, recorded, storage)
            stored_base = read_json(run.artifact(BASE), BASE) if path_exists(run.artifact(BASE)) else None
            base, encoder_run = checked_base(config, context, stored_base)
            _check_storage(storage)
            plan = _plan(context, config, base, encoder_run, storage, workers)
            plan.resume, plan.lock = run, lock
            return plan
    config = load_config(SweepConfig, config_path, overrides, seed)
    base, encoder_run = checked_base(config, context)
    _check_storage(storage)
    killed = _killed_sweep(context.root, config)
    if killed is not None:  # rerunning the same command continues it
        return prepare(context, workers=workers, storage=storage, resume=killed.id)
    return _plan(context, config, base, encoder_run, storage, workers)


def _check_storage(url: str | None) -> None:
    if url is not None:
        probe_storage(url)  # reachable, or an InputError naming it; nothing is written to it yet


def check_same_storage(run: Run, recorded: dict[str, Any], storage: str | None) -> None:
    """InputError unless a resume names the storage the sweep was made on (another would start it from zero)."""
    made_on = recorded.get("url")
    if made_on and storage is None:
        raise InputError(f"sweep {run.id} lives in {made_on}: give --storage again (passwords are not stored)")
    if made_on is None and storage is not None and recorded:
        raise InputError(f"sweep {run.id} lives in its own {JOURNAL}; resume it without --storage "
                         f"(not {redacted(storage)})")
    if made_on and storage is not None and redacted(storage) != made_on:
        raise InputError(f"sweep {run.id} lives in {made_on}, not {redacted(storage)}; resume it there")
    if made_on:
        probe_storage(storage or "", must_hold_studies=True)


def _killed_sweep(root: Path, config: SweepConfig) -> Run | None:
    """The newest sweep run with this very config that did not complete and is not running."""
    wanted = config.model_dump(mode="json")
    for path in reversed(iter_run_dirs(root, "sweep")):
        try:
            info = load_run_info(path)
            if info["status"] == "completed" or (info["status"] == "running" and not is_stale(info, path)):
                continue
            if Run(path).config() == wanted:
                return Run(path)
        except InputError:
            continue
    return None


def _plan(context: Context, config: SweepConfig, base: dict[str, Any], encoder_run: str | None, storage: str | None,
          workers: int) -> Plan:
    function = partial(run_sweep, base=base, encoder_run=encoder_run, storage=storage, workers=workers, context=context)
    return Plan("sweep", config, function, parents=[encoder_run] if encoder_run else [])


def _spec(run: Run, config: SweepConfig, study: str, storage: str | None, base: dict[str, Any],
          encoder_run: str | None, context: Context, index: int, workers: int) -> WorkerSpec:
    return WorkerSpec(study=study, storage=study_storage(config, storage, run),
                      config=config.model_dump(mode="json"), base=base, encoder_run=encoder_run, sweep_run=run.id,
                      root=str(context.root), memory_budget=context.memory_budget, index=index,
                      threads=threads_per_worker(workers))


def study_storage(config: SweepConfig, storage: str | None, run: Run) -> dict[str, Any]:
    return storage_spec(storage, str(run.path / JOURNAL), config.heartbeat_seconds, config.stale_seconds,
                        config.storage_patience_seconds)


def run_sweep(config: SweepConfig, run: Run, base: dict[str, Any], encoder_run: str | None, storage: str | None,
              workers: int, context: Context) -> dict[str, Any]:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec = study_storage(config, storage, run)
    if storage is None and repair_journal(run.artifact(JOURNAL)):  # a write torn by a full disk
        run.log_metrics({"journal_repaired": True})
    write_json_atomic(run.artifact("storage.json"), {"url": redacted(storage) if storage else None, "journal": JOURNAL})
    write_json_atomic(run.artifact(BASE), base)
    started = time.perf_counter()
    study = optuna.create_study(study_name=run.id, storage=open_storage(spec), load_if_exists=True,
                                directions=["minimize"] * len(config.objectives))
    study.set_user_attr(STUDY_ATTR, {"config": config.model_dump(mode="json"), "base": base, "encoder_run": encoder_run})
    requeue_dead_trials(study, gone_or_unclaimed)  # a resumed sweep: what its dead workers had running goes again
    specs = [_spec(run, config, run.id, storage, base, encoder_run, context, i, workers) for i in range(workers)]
    supervise(run, config, study, specs)
    search_seconds = time.perf_counter() - started
    holdout_all(study, config, specs[0], workers)
    write_trials_csv(run.artifact("trials.csv"), study, config)
    summary = sweep_summary(study, config)
    summary.update(search_seconds=search_seconds, workers=workers, study=run.id,
                   storage=redacted(storage) if storage else JOURNAL)
    run.log_metrics({"configurations": summary["configurations"], "search_seconds": search_seconds})
    return summary


HOLDOUT_STOPS = PoolStops(
    interrupted="the hold-out runs in progress end `interrupted`; the same command runs the hold-out again",
    worker_killed="its hold-out run is left stale and the others end `interrupted`; the same command runs the "
                  "hold-out again")


def holdout_all(study: Any, config: SweepConfig, spec: WorkerSpec, workers: int) -> None:
    """Rerun each front configuration on the hold-out seeds (stored in the study, so a resume skips them)."""
    from segctl.progress import progress_bar

    todo = [t for t in front(study, config)[: config.front_size] if holdout_attr(t.number) not in study.user_attrs]
    if not todo or not config.holdout_seeds:
        return
    seeds = len(config.holdout_seeds)
    jobs = [(spec, t.user_attrs["overrides"], seed) for t in todo for seed in config.holdout_seeds]
    with progress_bar("hold-out", len(jobs)) as advance:
        results = run_on_workers(run_seed, jobs, workers, spec.threads, HOLDOUT_STOPS,
                                 lambda index, result: advance(status=f"configuration {todo[index // seeds].number}"))
    for index, trial in enumerate(todo):
        study.set_user_attr(holdout_attr(trial.number), results[index * seeds:(index + 1) * seeds])


def run_join(config: SweepConfig, run: Run, study: str, storage: str, workers: int, base: dict[str, Any],
             encoder_run: str | None, context: Context) -> dict[str, Any]:
    """More workers for a study that lives in a database; the sweep that made it reports the results."""
    import optuna

    handle = load_study(study_storage(config, storage, run), study)
    write_json_atomic(run.artifact("storage.json"), {"url": redacted(storage), "joined": study})
    specs = [_spec(run, config, study, storage, base, encoder_run, context, i, workers) for i in range(workers)]
    started = supervise(run, config, handle, specs)  # the configurations' runs name this join run as parent
    mine = [t for t in handle.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if t.user_attrs.get(WORKER_ATTR) in started]
    runs = [seed["run"] for t in mine for seed in t.user_attrs.get(SEEDS_ATTR, [])]
    return {"joined": study, "configurations": len(mine), "trials": [t.number for t in mine],
            "seeds_run": len(runs), "runs": runs}
