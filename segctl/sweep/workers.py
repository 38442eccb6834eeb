"""One sweep worker: ask Optuna for a configuration, run it on every tuning seed, tell the result.

A worker runs each seed as an ordinary train-ac run, in-process (the compiled kernel is
loaded once per worker), whose parent is the sweep run (or the join run) and whose run.json
records the host. The per-seed figures are stored as trial attributes, so a sweep's results
can be read from the storage alone. Workers on one machine and on many share nothing but the
storage: a worker stops when the study holds `trials` configurations done.

Every configuration is a fresh draw from the study's history: the sampler is made anew for
each trial, seeded by the sweep's seed and the trial's number (never by which worker asks, so
a replacement worker or a resumed sweep does not repeat its predecessor's proposals), and a
draw that repeats a configuration done, running or waiting is set aside and drawn again.
While a configuration runs, a watch thread records its heartbeat (database storages) and ends
the worker when its parent, the sweep, is gone.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from segctl.config import EvaluateConfig, SweepConfig, TrainAcConfig
from segctl.errors import RunInterrupted, SegctlError, StoreError
from segctl.parent_watch import interrupt_if_orphaned
from segctl.sweep.sampler import (
    DUPLICATE_ATTR,
    MAX_REDRAWS,
    fresh_draw_sampler,
    repeated,
    suggest,
)

WORKER_ATTR = "worker"
SEEDS_ATTR = "seeds"
OVERRIDES_ATTR = "overrides"


def machine_name() -> str:
    """This machine, told apart from others of the same host name (the systemd machine id, if any)."""
    import uuid

    try:
        token = Path("/etc/machine-id").read_text().strip()[:12]
    except OSError:
        token = ""
    return f"{socket.gethostname()}/{token or format(uuid.getnode(), 'x')}"


def worker_id(pid: int | None = None) -> str:
    """`machine:pid`, how trials name the worker that runs them."""
    return f"{machine_name()}:{os.getpid() if pid is None else pid}"


def penalised(result: dict[str, Any], objective: str) -> float:
    """One seed's figure for an objective; a seed that never balanced counts as twice the budget."""
    if objective in ("train_mse", "validation_mse", "seconds"):  # train-sae: as measured
        return float(result[objective])
    budget = 2 * result["trials"]
    if objective == "first_balanced_trial":
        first = result["first_balanced_trial"]
        return float(first if first is not None else budget)
    if objective == "seconds_to_balance":
        first = result["first_balanced_trial"]
        return float((first if first is not None else budget) * result["ms_per_trial"] / 1000.0)
    if objective == "evaluation_unheld":
        return float(result[objective])
    ratio = result[objective]  # return_ratio or evaluation_return_ratio
    return float(ratio if ratio is not None else 1e6)


def objective_values(results: list[dict[str, Any]], objectives: list[str]) -> list[float]:
    """The median over seeds of each objective (each minimised)."""
    return [float(np.median([penalised(r, objective) for r in results])) for objective in objectives]


@dataclass
class WorkerSpec:
    """Everything a worker process needs (picklable: it crosses a process boundary)."""

    study: str
    storage: dict[str, Any]
    config: dict[str, Any]
    base: dict[str, Any]
    encoder_run: str | None
    sweep_run: str
    root: str
    memory_budget: float
    index: int = 0
    threads: int = 1  # torch / BLAS threads of this worker: the cores shared among the workers


def run_seed(spec: WorkerSpec, overrides: list[str], seed: int) -> dict[str, Any]:
    """One run of a configuration (its parent: the sweep run); its headline figures."""
    from segctl.jobs import train_ac, train_sae
    from segctl.rl.policies.policy import lqr_return
    from segctl.runner import Context, execute

    context = Context(Path(spec.root), spec.memory_budget)
    sweep = SweepConfig.model_validate(spec.config)
    if sweep.command == "train-sae":
        plan = train_sae.prepare(context, sweep.data, sweep.validation, None, overrides, seed, preset=spec.base)
        plan.parents = [*plan.parents, spec.sweep_run]
        run, summary = execute(plan, context)
        return {"seed": seed, "run": run.id, "host": socket.gethostname(), "train_mse": summary["train_mse"],
                "validation_mse": summary["validation_mse"], "seconds": summary["seconds"]}
    plan = train_ac.prepare(context, None, overrides, seed, encoder=spec.encoder_run, preset=spec.base)
    plan.parents = [*plan.parents, spec.sweep_run]
    run, summary = execute(plan, context)
    config = plan.config
    assert isinstance(config, TrainAcConfig)
    final = summary["final_greedy_return"]
    lqr = lqr_return(config)
    return {
        "seed": seed, "run": run.id, "host": socket.gethostname(),
        "first_balanced_trial": summary["first_balanced_trial"],
        "final_greedy_return": final,
        "return_ratio": abs(final) / abs(lqr) if final is not None and lqr else None,
        "lqr_return": lqr,
        "ms_per_trial": summary["ms_per_trial"], "trials": summary["trials"],
        **(evaluated_figures(sweep.evaluation, config, run.artifact("policy.npz")) if sweep.evaluation else {}),
    }


def evaluated_figures(evaluation: EvaluateConfig, config: TrainAcConfig, policy_file: Path) -> dict[str, Any]:
    """The evaluation objectives of a run's final policy: the fraction of its rollouts not held and the median
    ratio of its return to the LQR's (None where no LQR rollout had a return to compare)."""
    from segctl.evaluation import evaluate_policy, evaluation_summary
    from segctl.rl.policies.policy import load_policy

    evaluated = evaluate_policy(evaluation, config, load_policy(policy_file))
    summary = evaluation_summary(evaluated.rows, evaluated.horizon)
    return {"evaluation_unheld": 1.0 - summary["policy_held_fraction"],
            "evaluation_return_ratio": summary["median_return_ratio"]}


def next_trial(study: Any, total: int, poll_seconds: float = 1.0) -> Any | None:
    """A new trial, or None once `total` configurations are done.

    While the others still running would fill the study, wait: one of them may die (its
    trial then fails, as stale or from its supervisor, and is queued again for whoever is left).
    """
    from optuna.trial import TrialState

    counted = (TrialState.COMPLETE, TrialState.RUNNING)
    while True:
        fail_stale_trials(study)  # a database's silent trials: failed and queued again
        trials = study.get_trials(deepcopy=False, states=(*counted, TrialState.WAITING))
        done = sum(t.state == TrialState.COMPLETE for t in trials)
        waiting = any(t.state == TrialState.WAITING for t in trials)
        if done >= total:
            return None
        if not waiting and sum(t.state in counted for t in trials) >= total:
            time.sleep(poll_seconds)
            continue
        trial = study.ask()
        trial.set_user_attr(WORKER_ATTR, worker_id())  # at once: a trial killed before it is claimed by no one
        ahead = sum(1 for t in study.get_trials(deepcopy=False, states=counted) if t.number < trial.number)
        if ahead < total:
            return trial
        # Another worker took the last one meanwhile: this ask was one too many. Wait on with
        # the others rather than end: the sweep's summary must not be written while one runs.
        study.tell(trial, state=TrialState.PRUNED)


def fail_stale_trials(study: Any) -> None:
    """Optuna's stale-trial check (experimental there since 2.9, stable in use; its warning is noise here)."""
    import warnings

    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)


class WorkerWatch(threading.Thread):
    """Heartbeats for the running trial (database storages) and an end when the parent is gone.

    The parent's end is noticed by polling: a worker whose sweep was killed interrupts itself
    (segctl/parent_watch.py: its run ends as interrupted, and the worker exits if that does not end it).
    """

    def __init__(self, study: Any, interval: float):
        super().__init__(daemon=True, name="segctl-worker-watch")
        self.study = study
        self.interval = interval
        self.parent = os.getppid()
        self.trial_id: int | None = None
        self.stopped = threading.Event()

    def run(self) -> None:
        last_beat = 0.0
        while not self.stopped.wait(0.5):
            if interrupt_if_orphaned(self.parent, self.stopped):
                return
            if self.trial_id is not None and time.monotonic() - last_beat >= self.interval:
                self.beat()
                last_beat = time.monotonic()

    def beat(self) -> None:
        storage = self.study._storage  # Optuna's own heartbeat thread reaches it the same way
        if self.trial_id is None or not getattr(storage, "get_heartbeat_interval", lambda: None)():
            return
        try:
            storage.record_heartbeat(self.trial_id)
        except Exception:  # noqa: BLE001 - an outage: the next beat tries again; stale only after stale_seconds
            pass

    def watch(self, trial: Any | None) -> None:
        self.trial_id = None if trial is None else trial._trial_id  # the storage's id: Optuna has no public one
        self.beat()


def worker_main(spec: WorkerSpec) -> int:
    """The worker loop; returns the number of configurations this worker completed."""
    import optuna
    from optuna.trial import TrialState

    from segctl.progress import show_progress
    from segctl.sweep.storage import open_storage

    show_progress(False)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = SweepConfig.model_validate(spec.config)
    study = optuna.load_study(study_name=spec.study, storage=open_storage(spec.storage),
                              sampler=fresh_draw_sampler(config))
    watch = WorkerWatch(study, config.heartbeat_seconds)
    watch.start()
    done = redraws = 0
    failures = 0  # in a row, while the study has completed nothing
    try:
        while (trial := next_trial(study, config.trials, min(1.0, config.heartbeat_seconds / 2))) is not None:
            watch.watch(trial)
            overrides = [*config.set, *suggest(trial, config.space)]
            twin = repeated(study, trial)
            if twin is not None:  # the sampler proposed a configuration the study already has: draw again
                trial.set_user_attr(DUPLICATE_ATTR, twin)
                study.tell(trial, state=TrialState.PRUNED)
                watch.watch(None)
                redraws += 1
                if redraws >= MAX_REDRAWS:
                    break  # the space holds no configuration the study does not have
                continue
            redraws = 0
            trial.set_user_attr(OVERRIDES_ATTR, overrides)
            try:
                results = [run_seed(spec, overrides, seed) for seed in config.seeds]
            except SegctlError as error:  # not a valid config, or e.g. a diverging learner: this configuration failed
                if isinstance(error, (RunInterrupted, StoreError)):  # not the configuration's fault
                    raise
                trial.set_user_attr("error", str(error))
                study.tell(trial, state=TrialState.FAIL)
                watch.watch(None)
                failures += 1
                if failures >= FAILURES_BEFORE_STOP and not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
                    raise ConfigurationsFail(str(error)) from None
                continue
            trial.set_user_attr(SEEDS_ATTR, results)
            study.tell(trial, objective_values(results, config.objectives))
            watch.watch(None)
            done += 1
            failures = 0
    except (RunInterrupted, KeyboardInterrupt, StoreError, OSError):
        if watch.trial_id is not None:
            requeue_own(study, trial)
        raise
    finally:
        watch.stopped.set()
    return done


def requeue_own(study: Any, trial: Any) -> None:
    """Fail the interrupted worker's configuration and queue it again (best effort: the
    supervisor, or a database's heartbeat, does it otherwise)."""
    from optuna.trial import TrialState

    try:
        study.tell(trial, state=TrialState.FAIL)
        study.enqueue_trial(trial.params, user_attrs={"retry_of": trial.number}, skip_if_exists=False)
    except Exception:  # noqa: BLE001 - the storage may be what failed; the trial stays RUNNING for the others
        pass


FAILURES_BEFORE_STOP = 5
"""A worker whose first configurations all fail, with none completed anywhere, stops the sweep
(an error every point of the space shares) instead of asking for configurations forever."""
CONFIGURATIONS_FAIL = 3
"""The exit code of a worker that stopped for that reason."""
STORE_FAULT = 4
"""The exit code of a worker that could not write its runs or the journal (a full disk): the sweep stops."""


class ConfigurationsFail(SegctlError):
    """The configurations keep failing; the sweep stops."""


def failing_configurations(study: Any) -> str:
    """The sweep's message when its configurations keep failing: how many, and the last error."""
    from optuna.trial import TrialState

    failed = [t for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,)) if "error" in t.user_attrs]
    last = failed[-1].user_attrs["error"] if failed else "unknown"
    return f"{len(failed)} configurations failed and none completed; the last: {last}"


def worker_process(spec: WorkerSpec) -> None:
    """Entry of a worker process: exit 0 when the study is full, 1 when interrupted or failed."""
    import sys

    from segctl.files import describe_os_error
    from segctl.threads import limit_threads

    limit_threads(spec.threads)
    try:
        worker_main(spec)
    except ConfigurationsFail as error:
        print(f"sweep worker {os.getpid()}: configurations keep failing: {error}", file=sys.stderr)
        sys.exit(CONFIGURATIONS_FAIL)
    except StoreError as error:
        print(f"sweep worker {os.getpid()}: {error}", file=sys.stderr)
        sys.exit(STORE_FAULT)
    except (SegctlError, KeyboardInterrupt) as error:
        print(f"sweep worker {os.getpid()}: {error or 'interrupted'}", file=sys.stderr)
        sys.exit(1)
    except OSError as error:  # e.g. a full disk under the journal: one line, and the sweep stops
        print(f"sweep worker {os.getpid()}: cannot write the study: {describe_os_error(error)}", file=sys.stderr)
        sys.exit(STORE_FAULT)
