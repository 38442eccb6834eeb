"""`segctl train-ac --seeds 0-9`: several seeds of one config on all cores, each its own run.

Every seed is prepared once, here, by the single-seed command's `train_ac.prepare` (so a bad
config or encoder is one error, exit 2, before anything runs); each Plan then goes to a pool of
worker processes, which run it through the same `runner.execute`: each seed is an ordinary
train-ac run, bit for bit the run `segctl train-ac --seed N` makes. Workers share numba's on-disk cache,
so only the first compiles. Ctrl-C or SIGTERM to the command is passed on to each worker once
(the workers have process groups of their own, so a terminal's Ctrl-C does not reach them twice):
the runs in progress end `interrupted` and can be resumed one by one, and no further seed starts.
A worker whose command was killed outright interrupts its run itself (segctl/parent_watch.py).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, NamedTuple

from segctl.errors import InputError, RunFailed, RunInterrupted, SegctlError
from segctl.memory import check_memory
from segctl.parent_watch import watch_pool_worker
from segctl.runner import Context, Plan, interrupted_by
from segctl.runs import Run
from segctl.threads import cores_per_process, limited_threads

MAX_SEEDS = 10_000


def parse_seeds(text: str) -> list[int]:
    """'0-9', '3,5,8' or a mix ('0-3,10') -> the seeds, in order, each once."""
    seeds: list[int] = []
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        low, dash, high = part.partition("-")
        try:
            first, last = (int(low), int(high)) if dash else (int(part), int(part))
        except ValueError:
            raise InputError(f"--seeds {text!r}: give seeds as 0-9, 1,4,7 or a mix of both") from None
        if first > last:
            raise InputError(f"--seeds {text!r}: the range {part} is empty")
        if last - first + len(seeds) >= MAX_SEEDS:
            raise InputError(f"--seeds {text!r}: at most {MAX_SEEDS} seeds")
        seeds.extend(seed for seed in range(first, last + 1) if seed not in seeds)
    if not seeds:
        raise InputError("--seeds needs at least one seed")
    return seeds


class SeedResult(NamedTuple):
    seed: int
    run: Run | None  # None when the seed failed before its run was claimed
    summary: dict[str, Any] | None
    error: str | None


_stopping = threading.Event()
"""Set in a worker once a signal has reached it: it starts no further seed."""
_idle = threading.Event()
"""Set in a worker while no run is in progress (what the parent watch waits for)."""
NOT_STARTED = "not started: the command was interrupted"


def _worker_started() -> None:
    """Each worker, once: a process group of its own (the command passes each signal on exactly once: a
    second one inside a run's clean-up would garble it), a signal between runs stops it taking more, and
    a watch on its parent."""
    os.setpgrp()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: _stopping.set())
    _idle.set()
    watch_pool_worker(_idle)


def _run_plan(seed: int, plan: Plan, context: Context) -> SeedResult:
    """One seed's prepared plan, in a worker, through the runner like any command."""
    from segctl.progress import show_progress
    from segctl.runner import execute

    if _stopping.is_set():
        return SeedResult(seed, None, None, NOT_STARTED)
    show_progress(False)
    _idle.clear()
    try:
        run, summary = execute(plan, context)
        return SeedResult(seed, run, summary, None)
    except (SegctlError, KeyboardInterrupt) as error:
        if isinstance(error, (RunInterrupted, KeyboardInterrupt)):
            _stopping.set()
        return SeedResult(seed, None, None, str(error) or type(error).__name__)
    finally:
        _idle.set()


def prepare_seeds(
    context: Context, config_path: Path | None, overrides: list[str] | None, seeds: list[int], encoder: str | None,
    jobs: int | None,
) -> tuple[list[Plan], int]:
    """One plan per seed and the number of worker processes; every input checked, nothing written."""
    from segctl.jobs import train_ac

    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if not 1 <= jobs <= 256:
        raise InputError(f"--jobs must be 1 to 256, got {jobs}")
    plans = [train_ac.prepare(context, config_path, overrides, seed, encoder=encoder) for seed in seeds]
    workers = min(jobs, len(seeds))
    check_memory([need for plan in plans[:workers] for need in plan.needs], context.memory_budget)
    return plans, workers


def run_seeds(
    context: Context, seeds: list[int], plans: list[Plan], workers: int, on_done: Any = None
) -> list[SeedResult]:
    """Run each seed's plan on `workers` processes; one result per seed, in seed order."""
    results = {}
    with limited_threads(cores_per_process(workers)):  # the spawned interpreters read it before torch loads
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_started)
    received: list[int] = []

    def stop(signum: int, frame: object) -> None:
        received.append(signum)
        if len(received) == 1:
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        futures = [pool.submit(_run_plan, seed, plan, context) for seed, plan in zip(seeds, plans)]
        for future in as_completed(futures):
            result = future.result()
            results[result.seed] = result
            if on_done is not None:
                on_done(result)
    except KeyboardInterrupt:
        signum = received[0] if received else signal.SIGINT
        for worker in multiprocessing.active_children():  # only this pool's workers: the command has no other
            os.kill(worker.pid, signum)
        pool.shutdown(wait=True, cancel_futures=True)  # each ends its run; a later signal is only remembered
        raise RunInterrupted(f"{interrupted_by(signum)}: the seeds that were running end `interrupted` "
                             "(resume each with --resume)") from None
    except BrokenProcessPool:  # a worker killed outright (the OOM killer, SIGKILL): the pool stops the others
        pool.shutdown(wait=True, cancel_futures=True)
        raise RunFailed("a worker process died abruptly (killed, or out of memory): its run is left stale and the "
                        "others running end `interrupted`; `segctl runs list` shows them, resume each with "
                        "--resume") from None
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    pool.shutdown(wait=True)
    return [results[seed] for seed in seeds]
