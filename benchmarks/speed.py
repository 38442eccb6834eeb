"""Per-trial cost of the learner, today's kernel against the new one, side by side in one run.

    .venv/bin/python benchmarks/speed.py                 # 900 / 27,000 / 810,000 RBFs, 60 trials each
    .venv/bin/python benchmarks/speed.py --trials 200 --json benchmarks/results/speed.json

"today" is the kernel as it was before issue 14: trace updates applied directly to every
entry every step (`learning.trace_update = "direct"`) and RK4 with 18 sub-steps
(`integrator = "rk4"`). "new" is pending trace updates and two fixed DOP853 steps. Both
run the same preset, seed and trials, alternating in one process (one learner on the
machine at a time), so the ratio compares like with like. Also times one 0.02 s step of
each integrator inside a compiled loop.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from numba import njit

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segctl.config import TrainAcConfig, apply_overrides, read_toml, validate_config  # noqa: E402
from segctl.rl.training import Trainer, learner_settings  # noqa: E402
from segctl.segway.dynamics import INTEGRATORS, integrate, integrator_steps  # noqa: E402
from segctl.segway.parameters import SegwayParameters  # noqa: E402

PRESETS = {"900": "ac-link.toml", "27,000": "ac-link-wheel.toml", "810,000": "ac-full.toml"}
KERNELS = {
    "today": ['learning.trace_update="direct"', 'integrator="rk4"'],
    "new": ['learning.trace_update="pending"', 'integrator="dop853"'],
}


def ms_per_trial(preset: str, overrides: list[str], trials: int) -> float:
    config = validate_config(TrainAcConfig, apply_overrides(read_toml(REPO / "configs" / preset),
                                                            overrides + [f"trials={trials}", "eval_every=100000"]))
    trainer = Trainer(config, learner_settings(config))  # compiles (or loads) the kernel before timing
    while trainer.trials_done < trials:
        trainer.next_trial()
    return 1000.0 * trainer.learning_seconds / trials


@njit(cache=True)
def _many_steps(state: np.ndarray, count: int, steps: int, integrator: int, p: np.ndarray) -> float:
    x = state.copy()
    for i in range(count):
        x = integrate(x, 0.5 * np.sin(0.01 * i), 0.02, steps, integrator, p)
    return x[0]


def microseconds_per_step(integrator: str, count: int = 200_000) -> float:
    p = SegwayParameters().as_array()
    steps = integrator_steps(0.02, integrator)
    code = INTEGRATORS.index(integrator)
    start = np.array([-0.3, 0.0, 0.5, 1.0])
    _many_steps(start, 10, steps, code, p)
    started = time.perf_counter()
    _many_steps(start, count, steps, code, p)
    return 1e6 * (time.perf_counter() - started) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3, help="alternate today/new this many times; medians")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    results: dict[str, dict[str, float]] = {}
    for size, preset in PRESETS.items():
        times: dict[str, list[float]] = {name: [] for name in KERNELS}
        for _ in range(args.repeats):
            for name, overrides in KERNELS.items():
                times[name].append(ms_per_trial(preset, overrides, args.trials))
        today, new = statistics.median(times["today"]), statistics.median(times["new"])
        results[size] = {"today_ms": today, "new_ms": new, "ratio": today / new}
        print(f"{size:>8} RBFs ({preset}): today {today:7.2f} ms/trial, new {new:7.2f} ms/trial: {today / new:.2f}x")
    rk4, dop = microseconds_per_step("rk4"), microseconds_per_step("dop853")
    results["integrator"] = {"rk4_us": rk4, "dop853_us": dop, "ratio": rk4 / dop}
    print(f"one 0.02 s step: RK4 x 18 {rk4:.2f} us, DOP853 x 2 {dop:.2f} us: {rk4 / dop:.2f}x")
    if args.json:
        machine = {"cpu": platform.processor(), "python": platform.python_version()}
        args.json.write_text(json.dumps({"trials": args.trials, "machine": machine, "results": results}, indent=2))


if __name__ == "__main__":
    main()
