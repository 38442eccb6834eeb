"""The records the compiled learners take: a few NamedTuples in place of long argument lists."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from segctl.rl.kernel.replay_buffer import ReplayBuffer
from segctl.segway.plant import PlantDraw


class PlantRecord(NamedTuple):
    """The simulated segway, the sampling and the reward."""

    segway: np.ndarray  # SegwayParameters.as_array()
    sample_time: float
    substeps: int
    steps: int
    observed: np.ndarray  # indices of the observed variables in the full state
    state_weights: np.ndarray  # Q
    input_weight: float  # P
    periodic: np.ndarray  # bool per learner dimension: an angle, whose differences wrap
    integrator: int  # index in segway.dynamics.INTEGRATORS
    u_max: float  # the input's bound
    memory_poles: np.ndarray  # rho_i of the learner's input memory, appended to its observation (rl/kernel/actor_critic.py)


STEP_KINDS = ("exploration", "model", "lookahead")
"""The actor steps the compiled kernel knows, by their index in the LearnerRecord: Algorithm 1's exploration
gradient (Eq. 2.1.16), MLAC's lookahead through its process model (rl/kernel/process_model.py), and MLAC's
lookahead through mbac's learned model in imagined trials (rl/kernel/model_lookahead.py). Resolved once, from
the learner table, in rl/training.py's learner_settings: the kernel never reads the table."""
EXPLORATION_STEP, MODEL_STEP, LOOKAHEAD_STEP = (STEP_KINDS.index(kind) for kind in ("exploration", "model", "lookahead"))


class LearnerRecord(NamedTuple):
    """The learner's constants: one for real trials, one (with replay's rates) for replay."""

    step_kind: int  # the actor's step: an index into STEP_KINDS
    discount: float
    trace_decay: float
    critic_rate: float
    actor_rate: float
    window: int
    model_rate: float
    pending_trace: bool  # learning.trace_update = "pending" (see rl/kernel/updates.py); False in replay
    model_critic_rate: float  # Dyna-style critic steps on the model's transitions (replay only; 0 online)
    actor_lag: int = 0  # the exploration actor's delta_k pairs with the exploration of step k - 1 - actor_lag


class Weights(NamedTuple):
    """What learning changes."""

    critic: np.ndarray  # theta
    actor: np.ndarray  # vartheta
    model: np.ndarray  # MLAC's process model, (features, outputs, 2), else (0, 0, 2)
    buffer: ReplayBuffer  # the transitions kept for replay (capacity 0 when the config replays nothing)


class SparseFeatures(NamedTuple):
    """phi(x) as the kernels hold it: the active features' flat indices and values."""

    indices: np.ndarray
    values: np.ndarray
    size: int  # how many of them are in use


class Transition(NamedTuple):
    """One (x, u, r, x') with its TD error and the exploration its input carried."""

    observation: np.ndarray
    next_observation: np.ndarray
    reward: float
    u: float
    exploration: float  # Delta u: online, as applied; in replay, u - sat(pi(x)) under today's actor
    delta: float  # the TD error of Eq. 2.1.10


class TrialStart(NamedTuple):
    """How a trial begins and what it may do."""

    state: np.ndarray  # x_0, the full state
    first_input: float  # u_0 when random_first
    exploration: np.ndarray  # Delta u_0 .. Delta u_N
    learn: bool
    random_first: bool
    plant: PlantDraw  # this trial's segway, sensors and input path (segway/plant.py); ideal_draw for the ideal plant
    compensation: np.ndarray  # (band, width) of the controller's dead-zone inverse (rl/kernel/input_compensation.py)
    wheel_integral: float  # g of the actor's input minus g * (the measured wheel rates summed so far); 0: none
    link_filter: float  # c of the complementary filter the policy reads the link angle through; 0: none
