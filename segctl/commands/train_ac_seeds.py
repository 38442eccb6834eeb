"""`segctl train-ac --seeds 0-9`: several seeds of one config on all cores, each its own run.

Every seed is prepared once, here, by the single-seed command's `train_ac.prepare` (so a bad
config or encoder is one error, exit 2, before anything runs); each Plan then goes to a pool of
worker processes, which run it through the same `runner.execute`: each seed is an ordinary
train-ac run, bit for bit the run `segctl train-ac --seed N` makes. Workers share numba's on-disk cache,
so only the first compiles. The pool stops with the command (segctl/worker_pool.py): after Ctrl-C or
SIGTERM the runs in progress end `interrupted` and can be resumed one by one, and no further seed starts.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

from segctl.errors import InputError, RunInterrupted, SegctlError
from segctl.memory import check_memory
from segctl.runner import Context, Plan
from segctl.runs import Run
from segctl.threads import cores_per_process
from segctl.worker_pool import PoolStops, run_on_workers, stop_taking_work

MAX_SEEDS = 10_000
SEED_STOPS = PoolStops(
    interrupted="the seeds that were running end `interrupted` (resume each with --resume)",
    worker_killed="its run is left stale and the others running end `interrupted`; `segctl runs list` shows them, "
                  "resume each with --resume")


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


def _run_plan(seed: int, plan: Plan, context: Context) -> SeedResult:
    """One seed's prepared plan, in a worker, through the runner like any command."""
    from segctl.runner import execute

    try:
        run, summary = execute(plan, context)
        return SeedResult(seed, run, summary, None)
    except (SegctlError, KeyboardInterrupt) as error:
        if isinstance(error, (RunInterrupted, KeyboardInterrupt)):
            stop_taking_work()
        return SeedResult(seed, None, None, str(error) or type(error).__name__)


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
    return run_on_workers(_run_plan, [(seed, plan, context) for seed, plan in zip(seeds, plans)], workers,
                          cores_per_process(workers), SEED_STOPS,
                          None if on_done is None else lambda index, result: on_done(result))
