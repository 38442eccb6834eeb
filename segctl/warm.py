"""Compile segctl's kernels once, into numba's on-disk cache, before anyone waits for them.

A fresh checkout has no compiled kernels: the first train-ac of a learner compiles its trial kernel,
the imagined trials and the learner's own work (about a minute on a 2-core machine), and every process
that starts before the cache is written compiles them again. `scripts/setup.sh` runs this module once,
so a user's first command and the test suite's parallel workers load the kernels instead. It trains
one short run of each kind of learner (the kernels' types differ between them) on the ideal and the
realistic plant and on a code, collects a moment of data, and rolls out the Gymnasium env and the
policies `evaluate` uses.

    .venv/bin/python -m segctl.warm
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

PRESETS = ("ac-link.toml", "er-ac-link.toml", "mlac-link.toml", "mbac-link-wheel.toml", "mbac-link-memory.toml",
           "mbac-link-wheel-realistic.toml")
"""One of each kind of kernel: plain, with replay, MLAC's model actor, mbac's imagined trials, mbac's
linear start with the input memory, and with a delayed model that reads its history."""
ENCODED = ("drl.toml", "drl-mbac.toml")
"""Algorithm 3's kernels (the learner on a code), on a random encoder of the thesis's shape."""
SHORT = ["trials=2", "eval_every=1", "replay.capacity=400", "learner.imagined_trials=2"]


def warm_kernels(configs: Path) -> dict[str, float]:
    """Seconds each kind took to compile (or to load, once cached)."""
    import numpy as np

    from segctl.collection import collect
    from segctl.config import CollectConfig, TrainAcConfig, load_config, plant_file_overrides
    from segctl.rl.policies.policy import LqrPolicy, ObserverLqrPolicy, env_for, rollout
    from segctl.rl.training import Trainer, build_grid, learner_settings
    from segctl.sae.encoder_kernel import EncoderArrays
    from segctl.segway.dynamics import INTEGRATORS, step
    from segctl.segway.parameters import SegwayParameters

    seconds: dict[str, float] = {}
    for preset in PRESETS:
        started = time.perf_counter()
        data = load_config(TrainAcConfig, configs / preset).model_dump()
        overrides = [o for o in SHORT if not o.startswith("replay") or data["replay"]["updates"] > 0]
        overrides = [o for o in overrides if not o.startswith("learner") or data["learner"]]
        for plant in ([], plant_file_overrides(configs / "plant-realistic.toml")):
            config = load_config(TrainAcConfig, configs / preset, overrides + plant)
            trainer = Trainer(config, learner_settings(config))
            while trainer.trials_done < config.trials:
                trainer.next_trial()
        seconds[preset] = time.perf_counter() - started
    started = time.perf_counter()
    rng = np.random.default_rng(0)
    layers = [(rng.normal(size=(10, 4)), np.zeros(10)), (rng.normal(size=(3, 10)), np.zeros(3))]
    encoder = EncoderArrays.from_layers(layers, "tanh", np.zeros(4), np.ones(4))
    for preset in ENCODED:
        config = load_config(TrainAcConfig, configs / preset, ["trials=2", "eval_every=1", "learner.imagined_trials=2"]
                             if "mbac" in preset else ["trials=2", "eval_every=1"])
        trainer = Trainer(config, learner_settings(config, encoder, build_grid(config, [(-1.0, 1.0)] * 3)))
        while trainer.trials_done < config.trials:
            trainer.next_trial()
    seconds["encoded"] = time.perf_counter() - started
    started = time.perf_counter()
    for plant in ([], plant_file_overrides(configs / "plant-realistic.toml")):
        collect(load_config(CollectConfig, configs / "collect.toml", ["duration=0.1", *plant]))
    for integrator in INTEGRATORS:  # the plain-Python step of a batch of states
        step(np.zeros((2, 4)), 0.0, 0.01, SegwayParameters(), integrator=integrator)
    seconds["collect"] = time.perf_counter() - started
    started = time.perf_counter()
    config = load_config(TrainAcConfig, configs / "ac-link.toml", plant_file_overrides(configs / "plant-realistic.toml"))
    for policy in (ObserverLqrPolicy.design(config, config.plant), LqrPolicy(np.zeros(4), 5.0)):
        rollout(policy, env_for(config, horizon=0.1), np.array(config.trial.start_state), 0)
    seconds["evaluate"] = time.perf_counter() - started
    return seconds


def main() -> None:
    from segctl import cpu_profile

    problem = cpu_profile.profile_problem(cpu_profile.chosen_profile())
    if problem:  # as the CLI refuses: the kernels would be the host's, filed under the profile's name
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)
    repo = Path(__file__).resolve().parents[1]
    started = time.perf_counter()
    seconds = warm_kernels(repo / "configs")
    parts = ", ".join(f"{name} {value:.0f} s" for name, value in seconds.items())
    print(f"kernels compiled or loaded in {time.perf_counter() - started:.0f} s ({parts})")


if __name__ == "__main__":
    main()
