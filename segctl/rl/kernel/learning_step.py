"""The actor's step for one transition, the same for a real trial's step and a replayed one.

    "exploration" actor (Eq. 2.1.16):  vartheta <- vartheta + alpha_a delta Delta u phi(x)
    "model" actor (MLAC, rl/kernel/process_model.py): the process model learns the transition (normalised
        LMS), optionally the critic takes a Dyna-style step on the model's transition under the
        current policy (rates.model_critic_rate > 0: replay only), then the actor steps along
        the model's lookahead gradient dQ/du.

Which rates apply (the real trial's or replay's) and whether the critic's pending trace is part
of V (real trials with learning.trace_update = "pending") come with `rates`.
"""

from __future__ import annotations


from segctl.compiled import kernel
from segctl.rl.kernel.features import GridRecord
from segctl.rl.kernel.process_model import (
    ModelWork,
    actor_model_update,
    critic_model_update,
    model_targets,
    model_update,
)
from segctl.rl.kernel.records import MODEL_STEP, LearnerRecord, PlantRecord, SparseFeatures, Transition, Weights
from segctl.rl.kernel.updates import Trace, actor_exploration_update


@kernel
def actor_step(
    weights: Weights, grid: GridRecord, phi: SparseFeatures, step: Transition, plant: PlantRecord,
    rates: LearnerRecord, work: ModelWork, trace: Trace,
) -> None:
    """The actor's update (and MLAC's model's) for the transition `step`, phi = phi(step.observation)."""
    if rates.step_kind == MODEL_STEP:
        model_targets(step.observation, step.next_observation, step.reward, step.u, plant.input_weight,
                      plant.periodic, work.target)
        model_update(weights.model, phi.indices, phi.values, phi.size, step.u, rates.model_rate, work)
        if rates.model_critic_rate > 0.0:
            critic_model_update(weights, grid, phi, step.observation, plant, rates, work)
        actor_model_update(weights, grid, phi, step.observation, plant, rates, work, trace)
    else:
        actor_exploration_update(weights.actor, phi.indices, phi.values, phi.size,
                                 rates.actor_rate * step.delta * step.exploration)
