"""Experience replay for actor-critic (Adam, Busoniu and Babuska, IEEE Trans. SMC-C 42(2), 2012).

Every transition (x, u, r, x') of the learning trials is kept in a ring buffer of the
config's `replay.capacity`; after each trial, `replay.updates` transitions drawn
uniformly (by the trainer's seeded generator) are replayed:

    delta = r + gamma V(x') - V(x)                                   (Eq. 2.1.10)
    theta <- theta + alpha_c,replay delta phi(x)                       (Eq. 2.1.13, lambda = 0)
    er-ac:  vartheta <- vartheta + alpha_a,replay delta (u - sat(pi(x))) phi(x)   (Eq. 2.1.16)
    mlac:   the model learns the transition, the actor takes its lookahead step, and (with
            model.critic_rate > 0) the critic a TD(0) step on the model's transition under the
            current policy (Dyna-style: the value of the policy, not of the exploration).

The exploration of a replayed input is measured against the policy as it is now, which
is what makes old transitions informative (Adam et al., Section III). Replays cost
seconds, no trials: the simulator is never called.
"""

from __future__ import annotations

import numpy as np

from segctl.compiled import kernel
from segctl.rl.kernel.features import GridRecord, active_features, linear_value, window_sizes
from segctl.rl.kernel.learning_step import actor_step
from segctl.rl.kernel.process_model import ModelWork, model_work
from segctl.rl.kernel.records import LearnerRecord, PlantRecord, SparseFeatures, Transition, Weights
from segctl.rl.kernel.replay_buffer import ReplayBuffer
from segctl.rl.kernel.updates import critic_td0_update, empty_trace, saturate, td_error


def replay_shapes(capacity: int, dims: int) -> dict[str, tuple[int, ...]]:
    """The buffer's arrays as the checkpoint names them (replay_<field>)."""
    shapes = {"observations": (capacity, dims), "inputs": (capacity,), "rewards": (capacity,),
              "next_observations": (capacity, dims), "counters": (2,)}
    return {f"replay_{name}": shapes[name] for name in ReplayBuffer._fields}


def empty_buffer(capacity: int, dims: int) -> ReplayBuffer:
    return ReplayBuffer(np.zeros((capacity, dims)), np.zeros(capacity), np.zeros(capacity), np.zeros((capacity, dims)),
                        np.zeros(2, dtype=np.int64))


@kernel
def store_transition(
    buffer: ReplayBuffer, observation: np.ndarray, u: float, reward: float, next_observation: np.ndarray
) -> None:
    """Keep (x, u, r, x'); when full, the oldest transition makes room."""
    capacity = buffer.inputs.shape[0]
    if capacity == 0:
        return
    slot = buffer.counters[1]
    buffer.observations[slot] = observation
    buffer.inputs[slot] = u
    buffer.rewards[slot] = reward
    buffer.next_observations[slot] = next_observation
    buffer.counters[1] = (slot + 1) % capacity
    buffer.counters[0] = min(buffer.counters[0] + 1, capacity)


@kernel
def replay_updates(
    weights: Weights, grid: GridRecord, picks: np.ndarray, plant: PlantRecord, rates: LearnerRecord
) -> None:
    """Replay the transitions of weights.buffer at `picks`, in that order (see the module docstring);
    `rates` holds replay's rates and no pending trace."""
    buffer = weights.buffer
    dims = buffer.observations.shape[1]
    max_active, widest = window_sizes(grid)
    scratch = np.empty((dims, widest))
    indices = np.empty(max_active, dtype=np.int64)
    values = np.empty(max_active)
    next_indices = np.empty(max_active, dtype=np.int64)
    next_values = np.empty(max_active)
    work: ModelWork = model_work(dims, widest)
    no_trace = empty_trace(1, 1, dims, widest)  # replay runs between trials: theta holds everything
    for pick in picks:
        observation = buffer.observations[pick]
        u = buffer.inputs[pick]
        n = active_features(observation, grid, indices, values, scratch)
        n_next = active_features(buffer.next_observations[pick], grid, next_indices, next_values, scratch)
        delta = td_error(buffer.rewards[pick], rates.discount,
                         linear_value(weights.critic, next_indices, next_values, n_next),
                         linear_value(weights.critic, indices, values, n))
        critic_td0_update(weights.critic, indices, values, n, rates.critic_rate * delta)
        exploration = u - saturate(linear_value(weights.actor, indices, values, n), plant.u_max)
        step = Transition(observation, buffer.next_observations[pick], buffer.rewards[pick], u, exploration, delta)
        actor_step(weights, grid, SparseFeatures(indices, values, n), step, plant, rates, work, no_trace)
