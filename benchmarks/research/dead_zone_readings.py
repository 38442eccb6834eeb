"""The dead zone's band as mbac reads it after each real trial, one linear model pooled over every trial
(`dead_zone_estimate = "profile"`) against each trial its own (`"trial-profile"`), and each trial alone:
one seed of a preset learned again in-process, every real trial's upright transitions kept as the learner
saw them (observations and the inputs that acted).

    .venv/bin/python benchmarks/research/dead_zone_readings.py configs/mbac-full-realistic-linear.toml 9201 \\
        --set link_angle_filter=0.9 --set learner.compensation_margin=1.5

The plant's band in the input's units is 0.5 V x u_max / the motor's gain: 0.1, times 0.9-1.1 with the
realistic plant's parameter spread (each real trial its own draw). Results:
benchmarks/results/realistic-full/dead-zone-readings.txt.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import TrainAcConfig, load_config
from segctl.rl.learners.mbac import dead_zone
from segctl.rl.training import Trainer, learner_settings

POOLED, OWN = dead_zone.add_to_profile, dead_zone.add_trial_to_profile  # before main() wraps one of them


def readings(trials: list[tuple[np.ndarray, np.ndarray]], u_max: float) -> tuple[float, float, float]:
    """(pooled, own models, the last trial alone) after the trials given, each (observations, acted)."""
    dims = trials[0][0].shape[1]
    pooled = {name: np.zeros(shape) for name, shape in dead_zone.profile_statistics_shapes(dims).items()}
    own = {name: np.zeros(shape) for name, shape in dead_zone.trial_profile_shapes(dims).items()}
    alone = {name: np.zeros(shape) for name, shape in dead_zone.trial_profile_shapes(dims).items()}
    for observations, acted in trials:
        POOLED(pooled, observations, acted, u_max)
        OWN(own, observations, acted, u_max)
    OWN(alone, *trials[-1], u_max)
    return (dead_zone.profiled_dead_zone(pooled, u_max), dead_zone.trial_profiled_dead_zone(own, u_max),
            dead_zone.trial_profiled_dead_zone(alone, u_max))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", type=Path)
    parser.add_argument("seed", type=int)
    parser.add_argument("--set", action="append", default=[], dest="overrides", help="a config override, key=value")
    args = parser.parse_args()
    config = load_config(TrainAcConfig, args.config, [*args.overrides, f"seed={args.seed}"])
    if not config.learner.get("compensate_dead_zone") or config.learner.get("dead_zone_estimate") == "breaks":
        raise SystemExit("the preset must profile the dead zone (learner.dead_zone_estimate = 'profile' or 'trial-profile')")
    kept: list[tuple[np.ndarray, np.ndarray]] = []
    estimate = OWN if config.learner["dead_zone_estimate"] == "trial-profile" else POOLED

    def keeping(store: dict[str, np.ndarray], observations: np.ndarray, acted: np.ndarray, u_max: float) -> None:
        kept.append((observations.copy(), acted.copy()))
        estimate(store, observations, acted, u_max)

    setattr(dead_zone, estimate.__name__, keeping)  # the learner calls it through the module
    trainer = Trainer(config, learner_settings(config))
    u_max = config.segway.max_input
    print(f"# {args.config} seed {args.seed} {' '.join(args.overrides)}: the band read after each real trial "
          "(input units; the plant's about 0.1)")
    print("trial  balanced  pooled ('profile')  own models ('trial-profile')  the trial alone")
    for trial in range(1, config.trials + 1):
        record = trainer.next_trial()
        pooled, own, alone = readings(kept, u_max) if kept else (0.0, 0.0, 0.0)
        print(f"{trial:5d}  {int(record['balanced']):8d}  {pooled:18.2f}  {own:28.2f}  {alone:15.2f}", flush=True)


if __name__ == "__main__":
    main()
