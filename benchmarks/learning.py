"""Learning and speed of `train-ac` presets over seeds (issue 3 targets).

    .venv/bin/python benchmarks/learning.py configs/ac-link.toml --seeds 5
    .venv/bin/python benchmarks/learning.py configs/ac-link-wheel.toml --seeds 5 --jobs 2
    .venv/bin/python benchmarks/learning.py configs/ac-link-wheel.toml --seeds 10 --first-seed 1000 --jobs 2
    .venv/bin/python benchmarks/learning.py configs/drl.toml --encoder latest --seeds 10 --first-seed 1000

Report learning figures on hold-out seeds (--first-seed 1000: the sweeps tune on 0-4).

Per seed: first balanced greedy trial, final greedy return, ms per learning trial. Then
the median, how many seeds balanced within the budget, and the LQR's return on the same
reward. ms per trial is only meaningful with --jobs 1 (one learner on the machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import at_least, check_train_ac  # noqa: E402

import segctl  # noqa: F401,E402  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import TrainAcConfig, apply_overrides, read_toml, validate_config
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.policies.policy import env_for, lqr_baseline, rollout
from segctl.rl.training import Trainer, learner_settings
from segctl.segway.angles import wrap_angle
from segctl.stats import describe


def train_one(preset: str, overrides: list[str], seed: int, encoder: str | None = None,
              hold: float | None = None) -> dict[str, Any]:
    config = validate_config(TrainAcConfig, apply_overrides(read_toml(Path(preset)), overrides + [f"seed={seed}"]))
    if encoder:  # Algorithm 3: the frozen encoder of a train-sae run in the store ($SEGCTL_RUNS_DIR or ./runs)
        from segctl.run_inputs import usable_run
        from segctl.encoder import load_encoder
        from segctl.rl.training import build_grid
        from segctl.runs import runs_root

        arrays, ranges = load_encoder(usable_run(runs_root(), encoder, "train-sae"), config)
        settings = learner_settings(config, arrays, build_grid(config, ranges))
    else:
        settings = learner_settings(config)
    trainer = Trainer(config, settings)
    started = time.perf_counter()
    learning_seconds = []  # per real trial, with the learner's work between trials (imagined trials, replay)
    while trainer.trials_done < config.trials:
        learning_seconds.append(trainer.next_trial()["seconds"])
    summary = trainer.summary()
    summary["seed"] = seed
    first = summary["first_balanced_trial"]
    summary["seconds_to_balance"] = None if first is None else float(sum(learning_seconds[:first]))
    summary["wall_seconds"] = time.perf_counter() - started
    if hold:  # the final greedy policy for `hold` seconds: does it keep balancing after the trial's end?
        held = ActorCritic(dataclasses.replace(settings, steps=int(round(hold / config.trial.sample_time))),
                           critic=trainer.learner.critic, actor=trainer.learner.policy_actor)
        states = held.greedy_trial(np.array(config.trial.start_state)).states
        summary["largest_alpha_after_trial"] = float(np.abs(wrap_angle(states[settings.steps + 1:, 0])).max())
        summary["kept_balancing"] = summary["largest_alpha_after_trial"] < config.balance.threshold
    return summary


def lqr_return(preset: str, overrides: list[str]) -> float:
    config = validate_config(TrainAcConfig, apply_overrides(read_toml(Path(preset)), overrides))
    return rollout(lqr_baseline(config), env_for(config), np.array(config.trial.start_state)).total_reward


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("preset")
    parser.add_argument("--seeds", type=at_least(1), default=5)
    parser.add_argument("--first-seed", type=at_least(0), default=0, help="seeds first-seed .. first-seed + seeds - 1")
    parser.add_argument("--jobs", type=at_least(1), default=1)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    parser.add_argument("--json", type=Path, help="also write the results here")
    parser.add_argument("--encoder", help="a train-sae run (id or 'latest') to learn on its code (Algorithm 3)")
    parser.add_argument("--hold", type=float, help="also roll each final greedy policy out for this many seconds "
                        "and report whether it keeps |alpha| below the balance threshold after the trial's end")
    args = parser.parse_args()
    if args.hold is not None and not 0 < args.hold <= 3600:
        parser.error(f"--hold {args.hold}: seconds in (0, 3600]")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    check_train_ac(args.preset, args.overrides, args.encoder, seeds[-1])  # before any worker starts
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(train_one, [args.preset] * len(seeds), [args.overrides] * len(seeds), seeds,
                                 [args.encoder] * len(seeds), [args.hold] * len(seeds)))
    reference = lqr_return(args.preset, args.overrides)
    trials = results[0]["trials"]
    firsts = [r["first_balanced_trial"] for r in results]
    for r in results:
        print(f"seed {r['seed']}: first balanced {r['first_balanced_trial']}, final greedy return "
              f"{r['final_greedy_return']:.1f}, {r['ms_per_trial']:.2f} ms/trial, {r['wall_seconds']:.1f} s, "
              f"{r['seconds_to_balance']} s to balance")
    balanced_firsts = sorted(f if f is not None else float("inf") for f in firsts)
    median = statistics.median(balanced_firsts)
    finals = [r["final_greedy_return"] for r in results]
    print(f"{args.preset} {' '.join(args.overrides)}")
    print(f"  features {results[0]['features']}, trace window {results[0]['trace_window']}")
    print(f"  median first balanced trial: {median}; balanced by trial {trials}: {sum(f is not None for f in firsts)}/{len(firsts)}")
    print(f"  final greedy return: median {statistics.median(finals):.1f} (LQR {reference:.1f}, ratio {statistics.median(finals) / reference:.2f})")
    penalised = [f if f is not None else 2 * trials for f in firsts]  # never balanced: twice the budget
    ratios = [abs(f) / abs(reference) for f in finals]
    for name, values in (("first balanced trial", penalised), ("|return| / |LQR return|", ratios)):
        figures = describe(values, seed=0)
        print(f"  {name}: median {figures['median']:.4g}, IQM {figures['iqm']:.4g}, "
              f"95 % CI of the IQM {figures['iqm_ci95']}, seeds {seeds[0]}..{seeds[-1]}")
    print(f"  ms per trial: median {statistics.median(r['ms_per_trial'] for r in results):.2f} (jobs={args.jobs})")
    if args.hold:
        worst = [r["largest_alpha_after_trial"] for r in results]
        kept = sum(r["kept_balancing"] for r in results)
        print(f"  kept balancing to {args.hold:g} s: {kept}/{len(worst)} (largest |alpha| after the trial: "
              f"{[round(w, 3) for w in worst]})")
    to_balance = sorted(r["seconds_to_balance"] for r in results if r["seconds_to_balance"] is not None)
    if to_balance:
        print(f"  learning seconds to the first balanced trial: median {statistics.median(to_balance):.1f}, "
              f"largest {to_balance[-1]:.1f} (jobs={args.jobs})")
    if args.encoder:  # name the run the reference meant, so the figures stay attributable
        from segctl.run_inputs import usable_run
        from segctl.runs import runs_root

        args.encoder = usable_run(runs_root(), args.encoder, "train-sae").id
    if args.json:
        args.json.write_text(json.dumps({"preset": args.preset, "overrides": args.overrides, "encoder": args.encoder,
                                         "hold_seconds": args.hold, "results": results,
                                         "lqr_return": reference}, indent=2))


if __name__ == "__main__":
    main()
