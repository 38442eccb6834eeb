"""A learned model of the plant for imagined trials (the 'mbac' learner), fitted by least squares.

The model predicts the change of the observation over one sample, affine in the input,
from features psi of the observation: a constant, the observation itself (the linear
part a control engineer would identify) and a coarse grid of normalised RBFs (the
nonlinearity of a falling link):

    x_{k+1} - x_k = W_0' psi(x_k, h_k) + u_k W_1' psi(x_k, h_k),    psi(x, h) = (1, x, h, phi_model(x)),

with alpha's change wrapped. h holds optional input filters, h_{i,k+1} = rho_i h_{i,k} +
(1 - rho_i) u_k (zero at a trial's start from rest): what the model may know of a variable it
does not observe that the inputs drive (on link-only, the wheel's velocity); and optionally
the observation's last change x_k - x_{k-1} (`history`; zero at the start): with u_{k-1}'s
filter, how the link last accelerated tells the model what drove it. W = (W_0; W_1) is the
ridge least-squares solution over every real transition so far, kept as sufficient statistics (G = sum z z', B = sum z dx', with
z = (psi, u psi)), so a refit costs one solve and the data need not be stored:

    W = (G + ridge I)^-1 B.

With input breaks d_1 < .. < d_b (`input_breaks`), the change also holds a term of its own per
break, sum_j clip(u_k, -d_j, d_j) c_j (c_j fitted with W, rows of the constant only): an odd
piecewise-linear map of the input, wide enough for a motor's dead zone (an input of width d that
moves nothing acts as u - clip(u, -d, d)), which the affine input term alone cannot hold. Why: a
design in a model without it expects a small input to act; on a plant with a dead zone it does not,
and the design regulates too softly (docs/realistic-plant.md).

The model is trusted inside the box of the observations it was fitted on, widened by a
margin; an imagined trial is cut where it leaves that box (see rl/kernel/actor_critic.py).
It never calls the simulator.

On a code (train-ac --encoder) the model lives in the code's space: x above is the code,
which the model carries from step to step, and the reward's variables y (the observed
true-state variables, alpha wrapped) are read from it by a least-squares decoder on the
same features, y_k = D' psi(x_k, h_k), fitted on the real trials' (code, state) pairs. Its
statistics need only sum psi y' beside G: G's psi-block is the decoder's Gram matrix.
The reward of an imagined step is the task's reward of the decoded variables.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from segctl.compiled import inlined_kernel, kernel
from segctl.rl.kernel.features import GridRecord, RbfGrid, separable_features, window_sizes
from segctl.rl.kernel.records import PlantRecord
from segctl.segway.reward import observe, wrapped


NO_BREAKS = np.zeros(0)
"""No input breaks. Writable like every other model array (it is empty: nothing can be written): numba
types a read-only array apart, and a read-only default here compiled run_trial a second time."""


class LearnedModel(NamedTuple):
    """The model as the compiled trial takes it; `weights` with no rows means "the simulator steps"."""

    weights: np.ndarray  # (1 + dims + filters + grid size, dims, 2): W_0 in [..., 0], W_1 in [..., 1]
    grid: GridRecord  # the model's own (coarse) RBF grid
    low: np.ndarray  # (dims,) the trust box
    high: np.ndarray  # (dims,)
    poles: np.ndarray  # (filters,) rho_i of the input filters
    hidden_start: np.ndarray  # h at the imagined trial's start: (filters,), or (filters + dims,) with history
    decoder: np.ndarray  # (len(psi), observed) D on a code; no rows: the model's variables are the observed ones
    input_breaks: np.ndarray = NO_BREAKS  # (b,) d_j; weights then has b more rows, c_j in [len(psi) + j, :, 0]


def model_rows(dims: int, hidden: int, grid_size: int) -> int:
    """len(psi): a constant, the observation, h (input filters and history), the RBFs."""
    return 1 + dims + hidden + grid_size


def last_changes(observations: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """x_k - x_{k-1} along a trial (angles wrapped), zero at its start: the model's history."""
    changes = np.zeros_like(observations)
    changes[1:] = observations[1:] - observations[:-1]
    changes[1:, periodic] = (changes[1:, periodic] + np.pi) % (2 * np.pi) - np.pi
    return changes


def no_model(dims: int) -> LearnedModel:
    """The record a real trial passes: the simulator steps."""
    grid = RbfGrid.build([0.0] * dims, [1.0] * dims, [1] * dims, [1.0] * dims, [1] * dims).record()
    return LearnedModel(np.zeros((0, dims, 2)), grid, np.zeros(dims), np.zeros(dims), np.zeros(0), np.zeros(0),
                        np.zeros((0, dims)))


@kernel
def filter_input(filters: np.ndarray, poles: np.ndarray, u: float) -> None:
    """h_{i,k+1} = rho_i h_{i,k} + (1 - rho_i) u_k, in place: a first-order filter of the input, the
    model's (`learner.input_filters`) and the learner's own memory (`input_memory`) alike."""
    for i in range(poles.shape[0]):
        filters[i] = poles[i] * filters[i] + (1.0 - poles[i]) * u


def filtered_inputs(inputs: np.ndarray, poles: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """h_0 .. h_N of the input filters over a trial's inputs u_0 .. u_{N-1} (h_0 = start, or zero)."""
    hidden = np.zeros((inputs.shape[0] + 1, poles.shape[0]))
    if start is not None:
        hidden[0] = start
    for k, u in enumerate(inputs):
        hidden[k + 1] = hidden[k]
        filter_input(hidden[k + 1], poles, float(u))
    return hidden


@kernel
def model_features(
    observation: np.ndarray, hidden: np.ndarray, grid: GridRecord, indices: np.ndarray, values: np.ndarray,
    scratch: np.ndarray, starts: np.ndarray,
) -> int:
    """psi(x, h) in sparse form: the constant, x and h, then the active RBFs; returns how many.
    `scratch` and `starts` are the RBF windows' scratch (nothing is allocated)."""
    dims, filters = observation.shape[0], hidden.shape[0]
    indices[0] = 0
    values[0] = 1.0
    for d in range(dims):
        indices[1 + d] = 1 + d
        values[1 + d] = observation[d]
    for i in range(filters):
        indices[1 + dims + i] = 1 + dims + i
        values[1 + dims + i] = hidden[i]
    head = 1 + dims + filters
    n = separable_features(observation, grid, indices, values, scratch, starts, head)
    for j in range(n):
        indices[head + j] += head
    return head + n


@kernel
def model_scratch_sizes(grid: GridRecord, dims: int, hidden: int) -> tuple[int, int]:
    """(entries of sparse psi, widest window): the scratch a model step needs."""
    max_active, widest = window_sizes(grid)
    return 1 + dims + hidden + max_active, widest


@inlined_kernel
def clipped_input(u: float, limit: float) -> float:
    """clip(u, -limit, limit): what a dead zone of width `limit` takes from u (it acts as u - this)."""
    return min(max(u, -limit), limit)


@kernel
def predicted_change(
    weights: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, u: float, out: np.ndarray,
    breaks: np.ndarray,
) -> None:
    """out_o = sum_j psi_j (W_0[j, o] + u W_1[j, o]) + sum_j clip(u, -d_j, d_j) c_j[o]: the predicted change of
    each observed variable (c_j the last len(breaks) rows of W_0)."""
    first_break = weights.shape[0] - breaks.shape[0]
    for o in range(out.shape[0]):
        total = 0.0
        for j in range(n):
            total += values[j] * (weights[indices[j], o, 0] + u * weights[indices[j], o, 1])
        for j in range(breaks.shape[0]):
            total += clipped_input(u, breaks[j]) * weights[first_break + j, o, 0]
        out[o] = total


@kernel
def decoded_observation(decoder: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, out: np.ndarray) -> None:
    """out_o = sum_j psi_j D[j, o]: the reward's variables read from a code."""
    for o in range(out.shape[0]):
        total = 0.0
        for j in range(n):
            total += values[j] * decoder[indices[j], o]
        out[o] = total


@kernel
def design_rows(
    observations: np.ndarray, next_observations: np.ndarray, inputs: np.ndarray, hidden: np.ndarray,
    periodic: np.ndarray, grid: GridRecord, rows: np.ndarray, targets: np.ndarray, breaks: np.ndarray,
) -> None:
    """Dense least-squares rows z_k = (psi(x_k, h_k), u_k psi(x_k, h_k), clip(u_k, -d_j, d_j) for each break)
    and targets x_{k+1} - x_k (angles wrapped)."""
    count, dims = observations.shape
    m = (rows.shape[1] - breaks.shape[0]) // 2
    size, widest = model_scratch_sizes(grid, dims, hidden.shape[1])
    indices = np.empty(size, dtype=np.int64)
    values = np.empty(size)
    scratch = np.empty((dims, widest))
    starts = np.empty(dims, dtype=np.int64)
    rows[:] = 0.0
    for k in range(count):
        n = model_features(observations[k], hidden[k], grid, indices, values, scratch, starts)
        for j in range(n):
            rows[k, indices[j]] += values[j]
            rows[k, m + indices[j]] += inputs[k] * values[j]
        for j in range(breaks.shape[0]):
            rows[k, 2 * m + j] = clipped_input(inputs[k], breaks[j])
        for d in range(dims):
            change = next_observations[k, d] - observations[k, d]
            targets[k, d] = wrapped(change) if periodic[d] else change


class ModelStepWork(NamedTuple):
    """Scratch of the model's steps in one imagined trial (made once per trial)."""

    observation: np.ndarray  # the model's variables: the observed ones, or (on a code) the code it carries
    hidden: np.ndarray  # the model's input filters, h
    change: np.ndarray
    decoded: np.ndarray  # on a code: the reward's variables read from it
    indices: np.ndarray
    values: np.ndarray
    scratch: np.ndarray
    starts: np.ndarray


@kernel
def model_step_work(plant: PlantRecord, model: LearnedModel) -> ModelStepWork:
    dims = model.low.shape[0]
    size, widest = model_scratch_sizes(model.grid, dims, model.hidden_start.shape[0])
    return ModelStepWork(np.empty(dims), model.hidden_start.copy(), np.empty(dims), np.empty(plant.observed.shape[0]),
                         np.empty(size, dtype=np.int64), np.empty(size), np.empty((dims, widest)),
                         np.empty(dims, dtype=np.int64))


@kernel
def model_step(
    x: np.ndarray, u: float, plant: PlantRecord, model: LearnedModel, model_grid: GridRecord, work: ModelStepWork
) -> bool:
    """x_{k+1} by the learned model instead of the simulator: its observed entries move by the predicted
    change (alpha wrapped), or on a code the code moves and the observed entries are decoded from it;
    the others stay, the model's input filters and history advance. False where the prediction
    leaves the model's trust box. `model_grid` is model.grid, read once per trial (each read of a
    record's record builds it anew)."""
    if model.decoder.shape[0] > 0:
        return coded_model_step(x, u, plant.observed, model, model_grid, work)
    return observed_model_step(x, u, plant.observed, model, model_grid, work)


@inlined_kernel
def advance_hidden(hidden: np.ndarray, poles: np.ndarray, change: np.ndarray, u: float) -> None:
    """h_{k+1}: the input filters take u (the first len(poles) entries) and the history, if kept, the
    change just predicted."""
    filters = poles.shape[0]
    filter_input(hidden, poles, u)  # the loop runs over the poles: the filters only
    for j in range(hidden.shape[0] - filters):
        hidden[filters + j] = change[j]


@kernel
def observed_model_step(
    x: np.ndarray, u: float, observed: np.ndarray, model: LearnedModel, model_grid: GridRecord, work: ModelStepWork
) -> bool:
    """`model_step` of a model of the observed variables. Every record field is read once, at the top:
    read where it is used, each costs atomic reference counts every step."""
    weights, low, high, poles, breaks = model.weights, model.low, model.high, model.poles, model.input_breaks
    observation, hidden, change = work.observation, work.hidden, work.change
    indices, values, scratch, starts = work.indices, work.values, work.scratch, work.starts
    observe(x, observed, observation)
    n = model_features(observation, hidden, model_grid, indices, values, scratch, starts)
    predicted_change(weights, indices, values, n, u, change, breaks)
    advance_hidden(hidden, poles, change, u)
    trusted = True
    for j in range(observation.shape[0]):
        value = observation[j] + change[j]
        if observed[j] == 0:
            value = wrapped(value)
        observation[j] = value
        if not (low[j] <= value <= high[j]):
            trusted = False
    for j in range(observed.shape[0]):
        x[observed[j]] = observation[j]
    return trusted


@kernel
def coded_model_step(
    x: np.ndarray, u: float, observed: np.ndarray, model: LearnedModel, model_grid: GridRecord, work: ModelStepWork
) -> bool:
    """`model_step` of a model of a code: the code in `work.observation` moves, the observed entries of x
    are decoded from it."""
    weights, low, high, poles, decoder = model.weights, model.low, model.high, model.poles, model.decoder
    breaks = model.input_breaks
    observation, hidden, change, decoded = work.observation, work.hidden, work.change, work.decoded
    indices, values, scratch, starts = work.indices, work.values, work.scratch, work.starts
    n = model_features(observation, hidden, model_grid, indices, values, scratch, starts)
    predicted_change(weights, indices, values, n, u, change, breaks)
    advance_hidden(hidden, poles, change, u)
    trusted = True
    for j in range(observation.shape[0]):
        value = observation[j] + change[j]
        observation[j] = value
        if not (low[j] <= value <= high[j]):
            trusted = False
    n = model_features(observation, hidden, model_grid, indices, values, scratch, starts)
    decoded_observation(decoder, indices, values, n, decoded)
    for j in range(observed.shape[0]):
        x[observed[j]] = decoded[j]
    return trusted


class TrialRows(NamedTuple):
    """A real trial as least-squares data."""

    observations: np.ndarray  # (steps + 1, dims): the model's variables, alpha wrapped (or the code)
    hidden: np.ndarray  # (steps + 1, filters): the input filters along the trial
    rows: np.ndarray  # (steps, 2 len(psi))
    targets: np.ndarray  # (steps, dims)


def observed_variables(states: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """The observed columns of full states x_0 .. x_N, alpha wrapped to [-pi, pi)."""
    observations = states[:, observed].copy()
    periodic = observed == 0
    observations[:, periodic] = (observations[:, periodic] + np.pi) % (2 * np.pi) - np.pi
    return observations


def trial_rows(
    observations: np.ndarray, inputs: np.ndarray, periodic: np.ndarray, grid: RbfGrid, poles: np.ndarray,
    history: bool = False, breaks: np.ndarray = NO_BREAKS,
) -> TrialRows:
    """The design rows and targets of one trial of the model's variables x_0 .. x_N (alpha wrapped where
    `periodic`) and inputs u_0 .. u_{N-1}, started from rest (no input before it, so the filters start at zero)."""
    hidden = filtered_inputs(inputs, poles)
    if history:
        hidden = np.hstack([hidden, last_changes(observations, periodic)])
    columns = 2 * model_rows(observations.shape[1], hidden.shape[1], grid.size) + breaks.shape[0]
    rows, targets = np.empty((inputs.shape[0], columns)), np.empty((inputs.shape[0], observations.shape[1]))
    design_rows(observations[:-1], observations[1:], inputs, hidden, periodic, grid.record(), rows, targets, breaks)
    return TrialRows(observations, hidden, rows, targets)


def accumulate(gram: np.ndarray, cross: np.ndarray, rows: np.ndarray, targets: np.ndarray) -> None:
    """G += Z'Z, B += Z'dX: the sufficient statistics of least squares over every transition so far."""
    gram += rows.T @ rows
    cross += rows.T @ targets


def least_squares_weights(gram: np.ndarray, cross: np.ndarray, ridge: float, breaks: int = 0) -> np.ndarray:
    """W = (G + ridge I)^-1 B as (rows, dims, 2), with `breaks` input breaks' c_j as W_0's last rows (their
    W_1 zero); ValueError if ridge is not positive."""
    if not ridge > 0.0:
        raise ValueError(f"the model's ridge must be positive, got {ridge}")
    solution = np.linalg.solve(gram + ridge * np.eye(gram.shape[0]), cross)
    m = (gram.shape[0] - breaks) // 2
    weights = np.stack([solution[:m], solution[m:2 * m]], axis=2)
    if not breaks:
        return weights
    return np.concatenate([weights, np.stack([solution[2 * m:], np.zeros_like(solution[2 * m:])], axis=2)])


def decoder_weights(gram: np.ndarray, decoder_cross: np.ndarray, ridge: float) -> np.ndarray:
    """D = (G_psi + ridge I)^-1 sum psi y', G_psi the psi-block of the model's Gram matrix."""
    if not ridge > 0.0:
        raise ValueError(f"the model's ridge must be positive, got {ridge}")
    m = decoder_cross.shape[0]
    return np.linalg.solve(gram[:m, :m] + ridge * np.eye(m), decoder_cross)


def one_step_error(weights: np.ndarray, rows: np.ndarray, targets: np.ndarray) -> float:
    """RMS over steps and variables of the model's one-step prediction error on (rows, targets) (with input
    breaks: len(psi) + b weight rows, 2 len(psi) + b columns)."""
    m = rows.shape[1] - weights.shape[0]
    breaks = weights.shape[0] - m
    predicted = rows[:, :m] @ weights[:m, :, 0] + rows[:, m:2 * m] @ weights[:m, :, 1]
    predicted += rows[:, 2 * m:] @ weights[m:, :, 0] if breaks else 0.0
    return float(np.sqrt(np.mean((predicted - targets) ** 2)))
