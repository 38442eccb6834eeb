"""The sweep run's watch over its workers: replace the dead, requeue their configurations, stop them all.

A worker that dies mid-configuration has it failed and queued again at once and is replaced; on
one machine the sweep judges only its own workers (a worker id names its host and process).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from typing import Any

from segctl.config import (
    SweepConfig,
)
from segctl.errors import RunFailed, SegctlError, StoreError
from segctl.runs import Run, process_alive
from segctl.sweep.workers import (
    CONFIGURATIONS_FAIL,
    STORE_FAULT,
    WORKER_ATTR,
    WorkerSpec,
    failing_configurations,
    worker_id,
    worker_process,
)
from segctl.threads import cores_per_process, limited_threads


def threads_per_worker(workers: int) -> int:
    """The cores shared among the workers: never workers x all the cores."""
    return cores_per_process(workers)


def requeue_dead_trials(study: Any, dead: Any) -> int:
    """Fail and queue again the running trials whose worker (`host:pid`) `dead(worker)` says is gone."""
    from optuna.trial import TrialState

    count = 0
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if not dead(str(trial.user_attrs.get(WORKER_ATTR, ""))):
            continue
        study.tell(trial.number, state=TrialState.FAIL)
        study.enqueue_trial(trial.params, user_attrs={"retry_of": trial.number}, skip_if_exists=False)
        count += 1
    return count


def gone_from_this_host(worker: str) -> bool:
    """A worker of this machine whose process no longer exists (another machine's is not ours to
    judge, even under the same host name)."""
    _, _, pid = worker.rpartition(":")
    return pid.isdigit() and worker == worker_id(int(pid)) and not process_alive(int(pid))


def gone_or_unclaimed(worker: str) -> bool:
    """At a resume: `gone_from_this_host`, or a running trial no worker claimed (its worker was killed
    between asking for it and naming itself). Left running, such a trial would count as taken forever
    and the resumed workers would wait for it without end."""
    return worker == "" or gone_from_this_host(worker)


def supervise(run: Run, config: SweepConfig, study: Any, specs: list[WorkerSpec]) -> set[str]:
    """Run the workers to the end, replacing any that dies; Ctrl-C stops them all. The workers it ran."""
    from optuna.trial import TrialState

    from segctl.progress import progress_bar

    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no inherited locks or engines
    processes: dict[int, Any] = {}
    started: set[str] = set()  # every worker this supervisor ran: only their trials are its to requeue
    replacements = 0

    def start(spec: WorkerSpec) -> None:
        process = context.Process(target=worker_process, args=(spec,), daemon=False)
        with limited_threads(spec.threads):  # the spawned interpreter reads these before it imports torch
            process.start()
        processes[spec.index] = (process, spec)
        started.add(worker_id(process.pid))

    def dead_worker(worker: str) -> bool:
        alive = {worker_id(p.pid) for p, _ in processes.values() if p.is_alive()}
        return worker in started and worker not in alive

    for spec in specs:
        start(spec)
    try:
        with progress_bar("sweep", config.trials) as advance:
            shown = 0
            while processes:
                time.sleep(0.5)
                for index, (process, spec) in list(processes.items()):
                    if process.is_alive():
                        continue
                    del processes[index]
                    if process.exitcode == CONFIGURATIONS_FAIL:
                        raise RunFailed(failing_configurations(study))
                    if process.exitcode == STORE_FAULT:  # a full disk: retrying would only fail again
                        requeue_quietly(study, dead_worker)
                        raise StoreError("a sweep worker could not write its runs or the study (its message is above); "
                                         "free space and run the same command again to continue")
                    if process.exitcode != 0:  # killed or failed mid-configuration: its trial goes again
                        requeue_dead_trials(study, dead_worker)
                        replacements += 1
                        if replacements > 3 * len(specs):
                            raise RunFailed(f"sweep workers keep dying (exit code {process.exitcode}); see their runs")
                        start(spec)
                complete = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
                if complete > shown:
                    advance(status=f"{complete} configurations done", steps=complete - shown)
                    shown = complete
    finally:
        if processes:  # interrupted: stop the workers (one signal each), their trials go again
            stop_workers(process for process, _ in processes.values())
            requeue_quietly(study, dead_worker)
    return started


def requeue_quietly(study: Any, dead: Any) -> None:
    """requeue_dead_trials where the storage may be what failed (a full disk): a resume requeues them then."""
    try:
        requeue_dead_trials(study, dead)
    except (OSError, SegctlError):
        pass


def stop_workers(workers: Any) -> None:
    """Stop workers: Ctrl-C reached them with the supervisor (one process group), so first let
    them end their runs as interrupted; SIGINT those that did not get it; SIGTERM as a last resort.
    A second signal inside a worker's clean-up would only garble it."""
    import signal

    workers = list(workers)
    for grace, action in ((3.0, None), (20.0, signal.SIGINT), (10.0, signal.SIGTERM)):
        alive = [w for w in workers if w.is_alive()]
        if not alive:
            return
        for worker in alive:
            if action is not None:
                os.kill(worker.pid, action)
        deadline = time.monotonic() + grace
        for worker in alive:
            worker.join(timeout=max(deadline - time.monotonic(), 0.0))
