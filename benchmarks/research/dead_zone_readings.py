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


class Readings:
    """Every estimate's statistics over the real trials so far, each trial added once as the learner sees it."""

    def __init__(self, dims: int, u_max: float):
        self.u_max = u_max
        self.pooled = {name: np.zeros(shape) for name, shape in dead_zone.statistics_shapes("profile", dims).items()}
        self.own = {name: np.zeros(shape) for name, shape in dead_zone.statistics_shapes("trial-profile", dims).items()}
        self.alone = 0.0

    def add(self, observations: np.ndarray, acted: np.ndarray) -> None:
        POOLED(self.pooled, observations, acted, self.u_max)
        OWN(self.own, observations, acted, self.u_max)
        alone = {name: np.zeros_like(values) for name, values in self.own.items()}
        OWN(alone, observations, acted, self.u_max)
        self.alone = dead_zone.trial_profiled_dead_zone(alone, self.u_max)

    def bands(self) -> tuple[float, float, float]:
        """(pooled, own models, the last trial alone)."""
        return (dead_zone.profiled_dead_zone(self.pooled, self.u_max),
                dead_zone.trial_profiled_dead_zone(self.own, self.u_max), self.alone)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", type=Path)
    parser.add_argument("seed", type=int)
    parser.add_argument("--set", action="append", default=[], dest="overrides", help="a config override, key=value")
    args = parser.parse_args()
    config = load_config(TrainAcConfig, args.config, [*args.overrides, f"seed={args.seed}"])
    if not config.learner.get("compensate_dead_zone") or config.learner.get("dead_zone_estimate") == "breaks":
        raise SystemExit("the preset must profile the dead zone (learner.dead_zone_estimate = 'profile' or 'trial-profile')")
    u_max = config.segway.max_input
    readings = Readings(len(config.observed), u_max)
    estimate = OWN if config.learner["dead_zone_estimate"] == "trial-profile" else POOLED

    def keeping(store: dict[str, np.ndarray], observations: np.ndarray, acted: np.ndarray, limit: float) -> None:
        readings.add(observations, acted)
        estimate(store, observations, acted, limit)

    setattr(dead_zone, estimate.__name__, keeping)  # the learner calls it through the module
    trainer = Trainer(config, learner_settings(config))
    print(f"# {args.config} seed {args.seed} {' '.join(args.overrides)}: the band read after each real trial "
          "(input units; the plant's about 0.1)")
    print("trial  balanced  pooled ('profile')  own models ('trial-profile')  the trial alone")
    for trial in range(1, config.trials + 1):
        record = trainer.next_trial()
        pooled, own, alone = readings.bands()
        print(f"{trial:5d}  {int(record['balanced']):8d}  {pooled:18.2f}  {own:28.2f}  {alone:15.2f}", flush=True)


if __name__ == "__main__":
    main()
