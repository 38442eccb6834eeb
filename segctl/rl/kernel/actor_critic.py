"""The real trial every learner shares: Algorithm 1 (and 3 with an encoder), with ER's and MLAC's steps.

One trial runs in one compiled call (`run_trial`), over sparse RBF features, and reads as
Algorithm 1's pseudo-code; its steps are the named functions of rl/kernel/updates.py:

    x_k = F(x_{k-1}, u_{k-1}),  r_k = r(x_k, u_{k-1})                  (simulator, Eq. 3.1.6)
    delta_k = td_error(...)                                             (Eq. 2.1.10)
    trace and critic: push_trace, then accumulate_pending (default) or  (Eq. 2.1.12, 2.1.13)
                      critic_trace_update (learning.trace_update)
    actor: online_actor "exploration": actor_exploration_update         (Eq. 2.1.16)
           online_actor "model": model_update, actor_model_update       (rl/kernel/process_model.py)
    u_k = explore(pi(x_k), Delta u_k)                                   (Eq. 2.1.15)

Every transition is stored for replay when the config replays (rl/kernel/replay.py); what else a
learner does between trials is its own (rl/learners/).
Delta u_k is the exploration actually applied, sat(pi + Delta u) - sat(pi), so a
saturated input teaches the actor nothing it cannot do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from segctl.compiled import kernel
from segctl.rl.kernel.features import (
    GridRecord,
    RbfGrid,
    linear_value,
    separable_features,
    window_sizes,
)
from segctl.rl.kernel.input_compensation import NO_COMPENSATION, compensated_input
from segctl.rl.kernel.link_filter import filtered_link_angle
from segctl.rl.kernel.wheel_integral import integral_input
from segctl.rl.kernel.learned_model import (
    LearnedModel,
    coded_model_step,
    filter_input,
    model_step_work,
    no_model,
    observed_model_step,
)
from segctl.rl.kernel.learning_step import actor_step
from segctl.rl.kernel.model_lookahead import lookahead_actor_update, model_input_response
from segctl.rl.kernel.process_model import model_work
from segctl.rl.kernel.records import (
    EXPLORATION_STEP,
    LOOKAHEAD_STEP,
    STEP_KINDS,
    LearnerRecord,
    PlantRecord,
    SparseFeatures,
    TrialStart,
    Transition,
    Weights,
)
from segctl.rl.kernel.replay import empty_buffer, replay_updates, store_transition
from segctl.rl.kernel.replay_buffer import ReplayBuffer
from segctl.rl.kernel.updates import (
    accumulate_pending,
    actor_exploration_update,
    critic_trace_update,
    empty_trace,
    explore,
    flush_trace,
    keep_newest_product,
    pending_value,
    pending_value_kept,
    push_trace,
    saturate,
    td_error,
)
from segctl.sae.encoder_kernel import EncoderArrays, EncoderRecord, EncoderWork, encode_state_into, encoder_work
from segctl.segway.angles import wrap_angle
from segctl.segway.dynamics import INTEGRATORS, U_MAX_INDEX, integrate_into
from segctl.segway.plant import PlantDraw, applied_input, ideal_draw, measure_into
from segctl.segway.reward import observe, quadratic_reward_into, wrapped


def trace_window(trace_decay: float, discount: float, tolerance: float) -> int:
    """Steps kept in the truncated trace: the ages j with (lambda gamma)^j >= tolerance."""
    decay = trace_decay * discount
    if decay <= 0.0:
        return 1
    return max(1, int(math.floor(math.log(tolerance) / math.log(decay))) + 1)


class TrialArrays(NamedTuple):
    states: np.ndarray  # (steps + 1, 4), x_0 .. x_N
    inputs: np.ndarray  # (steps,), u_0 .. u_{N-1}, as commanded (through the dead-zone inverse, where one acts)
    rewards: np.ndarray  # (steps,), r_1 .. r_N
    td_errors: np.ndarray  # (steps,), delta_1 .. delta_N
    measured: np.ndarray  # (steps + 1, 4), what the sensors reported of x_0 .. x_N (the states, on the ideal plant)

    @classmethod
    def empty(cls, steps: int) -> "TrialArrays":
        return cls(np.empty((steps + 1, 4)), np.empty(steps), np.zeros(steps), np.zeros(steps),
                   np.empty((steps + 1, 4)))


@dataclass(frozen=True)
class LearnerSettings:
    """Everything fixed during learning, in the form the compiled trial takes."""

    grid: RbfGrid
    observed_indices: np.ndarray
    state_weights: np.ndarray
    input_weight: float
    discount: float
    trace_decay: float
    critic_rate: float
    actor_rate: float
    trace_window: int
    sample_time: float
    substeps: int
    steps: int
    segway: np.ndarray
    encoder: EncoderArrays
    algorithm: str = "ac"
    model_rate: float = 0.5
    arrays: dict[str, tuple[int, ...]] = field(default_factory=dict)  # the learner's and replay's, by name
    replay_capacity: int = 0
    replay_updates: int = 0
    replay_critic_rate: float = 0.0
    replay_actor_rate: float = 0.0
    integrator: str = "rk4"
    trace_update: str = "pending"
    model_critic_rate: float = 0.0
    input_memory: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the memory's poles rho_i
    actor_lag: int = 0  # learning.actor_lag: samples from an input to its first effect
    step_kind: str = "exploration"  # the learner's actor step in real trials (one of records.STEP_KINDS)
    link_filter: float = 0.0  # c of the link angle's complementary filter (rl/kernel/link_filter.py); 0: none

    def plant(self) -> PlantRecord:
        if self.encoder.enabled:  # a code has no angles
            periodic = np.zeros(self.encoder.code_size, dtype=np.bool_)
        else:
            periodic = np.asarray(self.observed_indices) == 0
        periodic = np.concatenate([periodic, np.zeros(len(self.input_memory), dtype=np.bool_)])
        return PlantRecord(self.segway, self.sample_time, self.substeps, self.steps, self.observed_indices,
                           self.state_weights, self.input_weight, periodic, INTEGRATORS.index(self.integrator),
                           float(self.segway[U_MAX_INDEX]), np.asarray(self.input_memory, dtype=np.float64))

    def learner(self) -> LearnerRecord:
        """The real trial's rates (no Dyna-style critic steps there)."""
        return LearnerRecord(STEP_KINDS.index(self.step_kind), self.discount, self.trace_decay, self.critic_rate,
                             self.actor_rate, self.trace_window, self.model_rate, self.trace_update == "pending", 0.0,
                             actor_lag=self.actor_lag)

    def replay_rates(self) -> LearnerRecord:
        """Replay's rates: its own critic and actor rates, no trace."""
        return LearnerRecord(STEP_KINDS.index(self.step_kind), self.discount, 0.0, self.replay_critic_rate,
                             self.replay_actor_rate, 1, self.model_rate, False, self.model_critic_rate)


@dataclass
class TrialResult:
    states: np.ndarray  # (steps + 1, 4), x_0 .. x_N: the true states
    inputs: np.ndarray  # (steps,), u_0 .. u_{N-1}: the commands (the motor gets them through the plant's input path)
    rewards: np.ndarray  # (steps,), r_1 .. r_N: the learner's, on what it measured
    td_errors: np.ndarray  # (steps,), delta_1 .. delta_N
    failed_step: int  # 0, or the first step whose values became non-finite
    cut_step: int = 0  # an imagined trial: 0, or the step where it left the model's trust box (arrays end before)
    measured: np.ndarray | None = None  # (steps + 1, 4): what the sensors reported; None: the states themselves

    @property
    def sensed(self) -> np.ndarray:
        """The full state as the learner's sensors reported it: what a learner may fit a model to."""
        return self.states if self.measured is None else self.measured

    @property
    def total_reward(self) -> float:
        return float(np.sum(self.rewards))


@kernel
def learner_observation(
    state: np.ndarray, observed: np.ndarray, encoder: EncoderRecord, out: np.ndarray, work: EncoderWork
) -> None:
    """What the learner sees: the observed variables (alpha wrapped), or the code of the full state."""
    if encoder.shapes.shape[0] > 0:
        full = work.state
        full[:] = state
        full[0] = wrapped(full[0])
        encode_state_into(full, encoder, out, work)
    else:
        observe(state, observed, out)


@kernel
def append_memory(memory: np.ndarray, out: np.ndarray) -> None:
    """The memory as the last entries of what the learner observes (after the observed variables)."""
    first = out.shape[0] - memory.shape[0]
    for i in range(memory.shape[0]):
        out[first + i] = memory[i]


@kernel
def learner_observations_of(states: np.ndarray, observed: np.ndarray, encoder: EncoderRecord, out: np.ndarray) -> None:
    work = encoder_work(encoder, states.shape[1])
    for k in range(states.shape[0]):
        learner_observation(states[k], observed, encoder, out[k], work)


def learner_observations(states: np.ndarray, settings: LearnerSettings) -> np.ndarray:
    """What the learner saw at each of a trial's states (the code, with an encoder), as in run_trial."""
    out = np.empty((states.shape[0], settings.grid.dimensions))
    learner_observations_of(np.ascontiguousarray(states), settings.observed_indices, settings.encoder.record(), out)
    return out


@kernel
def lagged_actor_update(
    actor: np.ndarray, k: int, scaled_delta: float, indices: np.ndarray, values: np.ndarray, size: int,
    exploration: float, lag_indices: np.ndarray, lag_values: np.ndarray, lag_sizes: np.ndarray,
    lag_explorations: np.ndarray,
) -> None:
    """Eq. 2.1.16 with a lag L: delta_k (alpha_a folded in) moves the actor at x_{k-1-L} along the
    exploration applied there, then step k - 1's features and exploration take that slot of the ring."""
    lag = lag_sizes.shape[0]
    slot = (k - 1) % lag
    if k - 1 >= lag:
        actor_exploration_update(actor, lag_indices[slot], lag_values[slot], lag_sizes[slot],
                                 scaled_delta * lag_explorations[slot])
    for i in range(size):
        lag_indices[slot, i] = indices[i]
        lag_values[slot, i] = values[i]
    lag_sizes[slot] = size
    lag_explorations[slot] = exploration


@kernel
def run_trial(
    start: TrialStart, weights: Weights, grid: GridRecord, plant: PlantRecord, encoder: EncoderRecord,
    rates: LearnerRecord, model: LearnedModel, out: TrialArrays,
) -> int:
    """One trial (Algorithm 1, or 3 with an encoder; MLAC's actor when rates.step_kind says so).

    The simulator steps, or, when `model` has weights, the learned model (an imagined trial,
    rl/kernel/learned_model.py). Updates the weights in place if `start.learn`. Returns 0; the 1-based
    step at which the TD error or the policy became non-finite (the trial stops there; the
    caller keeps its last good checkpoint); or minus the step at which an imagined trial left
    the model's trust box (it is cut there, that step unlearned).
    """
    imagined = model.weights.shape[0] > 0
    model_grid = model.grid
    step_work = model_step_work(plant, model)
    u_max = plant.u_max
    dims = grid.lows.shape[0]
    max_active, widest = window_sizes(grid)
    trace = empty_trace(rates.window, max_active, dims, widest)
    work = model_work(dims, widest)
    decay = rates.trace_decay * rates.discount
    pending = rates.pending_trace
    critic, actor = weights.critic, weights.actor
    buffer = weights.buffer  # read once: each read of a record's record builds it anew (refcounts)
    stores_transitions = buffer.inputs.shape[0] > 0
    previous_observation = np.empty(dims)
    observation = np.empty(dims)
    prev_indices = np.empty(max_active, dtype=np.int64)
    prev_values = np.empty(max_active)
    prev_factors = np.empty((dims, widest))
    prev_starts = np.empty(dims, dtype=np.int64)
    indices = np.empty(max_active, dtype=np.int64)
    values = np.empty(max_active)
    factors = np.empty((dims, widest))
    starts = np.empty(dims, dtype=np.int64)
    products = np.zeros(rates.window)  # phi_j' phi(x_k) of each trace entry, kept for the next step's V(x_k)
    previous_products = np.zeros(rates.window)
    # learning.actor_lag: the features and exploration of the last `lag` steps, in a ring (an input
    # that acts `lag` samples late is judged by the TD error of the transition it first changes)
    lag = rates.actor_lag
    lag_indices = np.zeros((max(lag, 1), max_active), dtype=np.int64)
    lag_values = np.zeros((max(lag, 1), max_active))
    lag_sizes = np.zeros(max(lag, 1), dtype=np.int64)
    lag_explorations = np.zeros(max(lag, 1))

    stages = np.empty((13, 4))  # the integrator's, the reward's and the encoder's scratch: nothing per step
    reward_scratch = np.empty(plant.observed.shape[0])
    encoding = encoder_work(encoder, 4)

    # Every record field and array the loop reads, read once here, and the state in one array the
    # simulator and the model move in place: a record field or a row view read in the loop costs
    # atomic reference counts every step (segctl/compiled.py).
    exploration = start.exploration
    observed, state_weights, memory_poles = plant.observed, plant.state_weights, plant.memory_poles
    active = grid.active
    states, inputs, rewards, td_errors, measured = out.states, out.inputs, out.rewards, out.td_errors, out.measured
    # the trial's plant (segway/plant.py): its parameters, sensors and input path; the ideal draw takes none
    # of their branches, so the ideal plant's numbers stay bit for bit
    draw = start.plant
    segway, noise, bias, quantum, difference = draw.segway, draw.noise, draw.bias, draw.quantum, draw.difference
    sensing = draw.sensing and not imagined
    dead_band, delay_line = draw.dead_band, np.zeros(draw.delay)
    shapes_input = (draw.delay > 0 or dead_band > 0.0) and not imagined
    # the controller's dead-zone inverse (rl/kernel/input_compensation.py): the motor, the model and the reward
    # get the command it makes of u; the learner's exploration and memory stay on u
    compensation = start.compensation
    compensating = compensation[0] > 0.0
    # integral action on the wheel (rl/kernel/wheel_integral.py): the command is of
    # u - g s_k, s_k the measured wheel rates summed before step k; the learner's exploration stays on u
    wheel_integral, wheel_sum = start.wheel_integral, 0.0
    integrating = wheel_integral != 0.0
    plant_u_max = segway[U_MAX_INDEX]
    previous_angles = np.zeros(2)
    x = start.state.copy()
    states[0] = x
    seen = np.empty(4)
    if sensing:
        measure_into(x, 0, noise, bias, quantum, difference, previous_angles, plant.sample_time, seen)
    sensed = seen if sensing else x  # what the sensors report of x (x itself on an exact plant)
    for i in range(4):
        measured[0, i] = sensed[i]
    # the link angle through a complementary filter (rl/kernel/link_filter.py): what the policy and critic read;
    # the data, the reward and the integral stay on what the sensors report
    link_filter = start.link_filter
    filtering = link_filter > 0.0 and not imagined
    acting = np.empty(4)
    for i in range(4):
        acting[i] = sensed[i]
    link_angle = sensed[0]
    policy_view = acting if filtering else sensed
    memory = np.zeros(memory_poles.shape[0])
    learner_observation(policy_view, observed, encoder, previous_observation, encoding)
    append_memory(memory, previous_observation)
    coded = encoder.shapes.shape[0] > 0
    coded_model = imagined and model.decoder.shape[0] > 0  # the model carries the code itself
    if coded_model:
        step_work.observation[:] = previous_observation
    n_prev = separable_features(previous_observation, grid, prev_indices, prev_values, prev_factors, prev_starts)
    policy = saturate(linear_value(actor, prev_indices, prev_values, n_prev), u_max)
    u = saturate(start.first_input, u_max) if start.random_first else policy
    applied_exploration = u - policy  # Delta u_0: the random first input is exploration too

    for k in range(1, plant.steps + 1):
        shaped = integral_input(u, wheel_integral, wheel_sum, u_max) if integrating else u
        command = compensated_input(shaped, compensation, u_max) if compensating else shaped
        if integrating:
            wheel_sum += sensed[3]
        inputs[k - 1] = command
        filter_input(memory, memory_poles, u)  # the learner's memory of its input (`input_memory`)
        if imagined:  # the model moves x in place: it becomes x_k (model_step's dispatch, written
            # out: through model_step its four records would cost reference counts every step)
            model_input = applied_input(command, k - 1, delay_line, 0.0, plant_u_max) if delay_line.shape[0] > 0 else command
            if coded_model:
                trusted = coded_model_step(x, model_input, observed, model, model_grid, step_work)
            else:
                trusted = observed_model_step(x, model_input, observed, model, model_grid, step_work)
            for i in range(4):
                states[k, i] = x[i]
            if not trusted:
                flush_trace(critic, trace)
                return -k
        else:
            motor_input = applied_input(command, k - 1, delay_line, dead_band, plant_u_max) if shapes_input else command
            integrate_into(x, motor_input, plant.sample_time, plant.substeps, plant.integrator, segway, stages, x)
            for i in range(4):
                states[k, i] = x[i]
            if sensing:
                measure_into(x, k, noise, bias, quantum, difference, previous_angles, plant.sample_time, seen)
        for i in range(4):
            measured[k, i] = sensed[i]
        if filtering:
            link_angle = filtered_link_angle(link_angle, sensed[0], sensed[2], link_filter, plant.sample_time)
            for i in range(4):
                acting[i] = sensed[i]
            acting[0] = link_angle
        reward = quadratic_reward_into(sensed, command, observed, state_weights, plant.input_weight, reward_scratch)
        rewards[k - 1] = reward
        if coded_model:
            observation[:] = step_work.observation
        else:
            if coded:
                learner_observation(policy_view, observed, encoder, observation, encoding)
            else:  # observe() directly: the encoder's records, passed every step, cost reference counts
                observe(policy_view, observed, observation)
            append_memory(memory, observation)
        n = separable_features(observation, grid, indices, values, factors, starts)
        value = linear_value(critic, indices, values, n)  # V(x_k) = theta_k' phi(x_k) (Eq. 2.1.18)
        previous_value = linear_value(critic, prev_indices, prev_values, n_prev)
        if pending:  # theta_k's pending part; for x_{k-1} from the products kept a step before
            value += pending_value(trace, starts, factors, active, products)
            previous_value += pending_value_kept(trace, previous_products)
        delta = td_error(reward, rates.discount, value, previous_value)
        raw_policy = linear_value(actor, indices, values, n)  # pi(x_k, vartheta_{k-1}), before the update
        td_errors[k - 1] = delta
        if not (math.isfinite(delta) and math.isfinite(raw_policy)):
            flush_trace(critic, trace)
            return k
        if start.learn:
            push_trace(trace, prev_indices, prev_values, n_prev, prev_starts, prev_factors, critic)
            if pending:
                keep_newest_product(trace, starts, factors, active, products)
                accumulate_pending(trace, rates.critic_rate * delta, decay)
            else:
                critic_trace_update(critic, trace, rates.critic_rate * delta, decay)
            if rates.step_kind == EXPLORATION_STEP:
                if lag == 0:  # actor_step's exploration branch, called directly: building its records costs 0.6 us a step
                    actor_exploration_update(actor, prev_indices, prev_values, n_prev,
                                             rates.actor_rate * delta * applied_exploration)
                else:
                    lagged_actor_update(actor, k, rates.actor_rate * delta, prev_indices, prev_values, n_prev,
                                        applied_exploration, lag_indices, lag_values, lag_sizes, lag_explorations)
            elif rates.step_kind == LOOKAHEAD_STEP:  # (imagined trials only) MLAC's actor through the model
                model_input_response(model.weights, step_work, work.prediction, work.slope)
                step = Transition(previous_observation, observation, reward, u, applied_exploration, delta)
                lookahead_actor_update(weights, grid, SparseFeatures(prev_indices, prev_values, n_prev), step, plant,
                                       rates, work, trace)
            else:  # MLAC's model step, or any other kind: rl/kernel/learning_step.py's actor_step dispatches it
                step = Transition(previous_observation, observation, reward, u, applied_exploration, delta)
                actor_step(weights, grid, SparseFeatures(prev_indices, prev_values, n_prev), step, plant, rates, work,
                           trace)
            if stores_transitions:
                store_transition(buffer, previous_observation, u, reward, observation)
        u, applied_exploration = explore(saturate(raw_policy, u_max), exploration[k], u_max)
        prev_indices, indices = indices, prev_indices
        prev_values, values = values, prev_values
        prev_factors, factors = factors, prev_factors
        prev_starts, starts = starts, prev_starts
        previous_products, products = products, previous_products
        previous_observation, observation = observation, previous_observation
        n_prev = n
    flush_trace(critic, trace)
    return 0


class ActorCritic:
    """Critic and actor weights on one RBF grid (and MLAC's model, ER's buffer), and the trials that change them."""

    def __init__(self, settings: LearnerSettings, critic: np.ndarray | None = None, actor: np.ndarray | None = None):
        self.settings = settings
        size = settings.grid.size
        self.critic = np.zeros(size) if critic is None else np.ascontiguousarray(critic, dtype=np.float64)
        self.actor = np.zeros(size) if actor is None else np.ascontiguousarray(actor, dtype=np.float64)
        if self.critic.shape != (size,) or self.actor.shape != (size,):
            raise ValueError(f"weights must have {size} entries, one per feature")
        self.arrays = {name: np.zeros(shape) for name, shape in settings.arrays.items()}  # the checkpoint's extras
        if actor is not None and "policy_actor" in self.arrays:  # a learner built from a policy acts with it
            self.arrays["policy_actor"][:] = self.actor
        if "replay_counters" in self.arrays:
            self.arrays["replay_counters"] = np.zeros(2, dtype=np.int64)
        self.model = self.arrays.get("model", np.zeros((0, 0, 2)))
        self.buffer = (ReplayBuffer(*(self.arrays[f"replay_{name}"] for name in ReplayBuffer._fields))
                       if settings.replay_capacity else empty_buffer(0, settings.grid.dimensions))
        self._records = (settings.grid.record(), settings.plant(), settings.encoder.record(), settings.learner())
        self._no_model = no_model(len(settings.observed_indices))
        self._ideal_draw = ideal_draw(settings.segway)

    def trial(
        self,
        start_state: np.ndarray,
        exploration: np.ndarray,
        first_input: float | None,
        learn: bool,
        actor: np.ndarray | None = None,
        plant_draw: PlantDraw | None = None,
    ) -> TrialResult:
        """Run one trial; `first_input=None` starts with the policy's own input (greedy). `actor`
        replaces the learning actor for a trial that does not learn. `plant_draw`: the trial's plant
        (segway/plant.py), of len(exploration) - 1 steps; the ideal plant of the settings by default."""
        s = self.settings
        steps = exploration.shape[0] - 1
        draw = self._ideal_draw if plant_draw is None else plant_draw
        if exploration.ndim != 1 or steps < 1:
            raise ValueError(f"exploration must have one entry per step and one more ({s.steps + 1} for a trial)")
        if draw.noise.shape[0] not in (0, steps + 1):
            raise ValueError(f"the plant draw's noise has {draw.noise.shape[0]} samples for {steps + 1}")
        out = TrialArrays.empty(steps)
        grid, plant, encoder, rates = self._records
        if steps != s.steps:
            plant = plant._replace(steps=steps)
        start = TrialStart(np.asarray(start_state, dtype=np.float64), 0.0 if first_input is None else float(first_input),
                           exploration, learn, first_input is not None, draw, self.compensation, self.wheel_integral,
                           self.link_filter)
        weights = self._weights()
        if actor is not None:
            if learn:
                raise ValueError("a trial that learns uses the learning actor")
            weights = weights._replace(actor=actor)
        failed = run_trial(start, weights, grid, plant, encoder, rates, self._no_model, out)
        return TrialResult(out.states, out.inputs, out.rewards, out.td_errors, failed,
                           measured=out.measured if draw.sensing else None)

    def imagined_trial(
        self, model: LearnedModel, start_state: np.ndarray, exploration: np.ndarray, lookahead: bool = False,
        learn: bool = True, actor: np.ndarray | None = None, delay: int = 0,
    ) -> TrialResult:
        """A learning trial of len(exploration) - 1 steps in the learned model (the simulator is not called);
        cut where the model leaves its trust box. Costs seconds, no trials. `lookahead`: the actor follows
        the model's lookahead gradient (rl/kernel/model_lookahead.py) instead of the exploration; `learn=False`:
        the weights stay as they are (a policy scored in the model), and `actor` may then replace the
        learning actor, as in `trial`. `delay`: each input reaches the model that many samples late, as
        a delayed motor's (mbac's `learner.model_delay`)."""
        steps = exploration.shape[0] - 1
        grid, plant, encoder, rates = self._records
        if model.decoder.shape[0] > 0 and encoder.shapes.shape[0] == 0:
            raise ValueError("a model of a code (with a decoder) needs a learner on that code")
        if lookahead:
            if encoder.shapes.shape[0] > 0 or rates.step_kind != EXPLORATION_STEP:
                raise ValueError("the lookahead actor needs the observed variables and an exploration actor")
            rates = rates._replace(step_kind=LOOKAHEAD_STEP)
        out = TrialArrays.empty(steps)
        draw = self._ideal_draw if delay == 0 else self._ideal_draw._replace(delay=delay)  # the model's input delay
        start = TrialStart(np.asarray(start_state, dtype=np.float64), 0.0, exploration, learn, False, draw,
                           self.compensation, self.wheel_integral, self.link_filter)
        weights = self._weights()
        if actor is not None:
            if learn:
                raise ValueError("a trial that learns uses the learning actor")
            weights = weights._replace(actor=actor)
        end = run_trial(start, weights, grid, plant._replace(steps=steps), encoder, rates, model, out)
        if end >= 0:
            return TrialResult(out.states, out.inputs, out.rewards, out.td_errors, end)
        cut = -end
        return TrialResult(out.states[:cut], out.inputs[:cut - 1], out.rewards[:cut - 1], out.td_errors[:cut - 1], 0,
                           cut)

    def replay(self, picks: np.ndarray) -> None:
        """Replay the stored transitions at `picks` (rl/kernel/replay.py); costs no trial."""
        grid, plant, _, _ = self._records
        replay_updates(self._weights(), grid, np.asarray(picks, dtype=np.int64), plant, self.settings.replay_rates())

    def _weights(self) -> Weights:
        return Weights(self.critic, self.actor, self.model, self.buffer)

    @property
    def transitions_held(self) -> int:
        return int(self.buffer.counters[0])

    @property
    def policy_actor(self) -> np.ndarray:
        """The actor that greedy evaluations and the exported policy use: the learner's `policy_actor`
        array where it keeps one (mbac's average of its actor, say), else the learning actor itself."""
        kept = self.arrays.get("policy_actor")
        return kept if kept is not None and kept.size else self.actor

    @property
    def compensation(self) -> np.ndarray:
        """(band, width) of the dead-zone inverse in front of the motor (rl/kernel/input_compensation.py): the
        learner's `input_compensation` array where it keeps one (mbac's `compensate_dead_zone`), else none."""
        kept = self.arrays.get("input_compensation")
        return kept if kept is not None else NO_COMPENSATION

    @property
    def wheel_integral(self) -> float:
        """g of the integral action on the wheel (rl/kernel/wheel_integral.py): the
        learner's `wheel_integral` array where it keeps one (mbac's `learner.wheel_integral`), else 0 (none)."""
        kept = self.arrays.get("wheel_integral")
        return float(kept[0]) if kept is not None else 0.0

    @property
    def link_filter(self) -> float:
        """c of the complementary filter the policy reads the link angle through (rl/kernel/link_filter.py)."""
        return self.settings.link_filter

    def greedy_trial(self, start_state: np.ndarray, plant_draw: PlantDraw | None = None, steps: int | None = None
                     ) -> TrialResult:
        """No exploration, no learning: the policy as it stands (`policy_actor`), for the trial's steps
        or `steps` (a longer horizon), on the ideal plant or `plant_draw`."""
        steps = self.settings.steps if steps is None else steps
        return self.trial(start_state, np.zeros(steps + 1), None, learn=False, actor=self.policy_actor,
                          plant_draw=plant_draw)


def first_balanced_index(balanced_flags: list[bool]) -> int | None:
    """The index of the first greedy evaluation from which every later one balanced (None if the last fell)."""
    first = None
    for index, is_balanced in enumerate(balanced_flags):
        if not is_balanced:
            first = None
        elif first is None:
            first = index
    return first


def balanced(states: np.ndarray, sample_time: float, window: float = 2.0, threshold: float = 0.1) -> bool:
    """|alpha| < threshold (wrapped) throughout the last `window` seconds of a trial."""
    last = max(1, int(round(window / sample_time)))
    alphas = np.abs(wrap_angle(states[-last:, 0]))
    return bool(np.all(alphas < threshold))
