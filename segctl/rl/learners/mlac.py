"""'mlac': model-learning actor-critic (Grondman et al. 2012; rl/kernel/process_model.py).

Real trials fit the process model online (normalised LMS) and take the actor's step along
the model's one-step lookahead gradient; replay ([replay], optional) repeats both on
stored transitions, and [model] critic_rate > 0 adds Dyna-style critic steps there.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from segctl.rl.learners import Learner, register

if TYPE_CHECKING:
    from segctl.config import TrainAcConfig
    from segctl.memory import Need


def model_shape(config: TrainAcConfig) -> tuple[int, int, int]:
    """(features, outputs, 2): per feature, the observation's change and r + P u^2, affine in u."""
    return (config.features.size, len(config.features.counts) + 1, 2)


def arrays(config: TrainAcConfig) -> dict[str, tuple[int, ...]]:
    return {"model": model_shape(config)}


def memory(config: TrainAcConfig) -> list[Need]:
    from segctl.memory import FLOAT, Need

    features, outputs, _ = model_shape(config)
    return [Need("features.counts (mlac's model)", 3.0 * 2 * outputs * features * FLOAT,
                 f"{features:.3g} features x {outputs} outputs x 2")]


LEARNER = register(Learner(
    name="mlac",
    description="model-learning actor-critic (Grondman et al. 2012, [model]; [replay] optional)",
    colour="tab:green",
    online_actor="model",
    replay="optional",
    arrays=arrays,
    memory=memory,
))
