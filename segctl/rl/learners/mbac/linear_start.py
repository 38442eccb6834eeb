"""A linear feedback designed in mbac's learned model, for the actor (`learner.linear_start`).

The candidate policy is a saturated linear feedback of what the learner observes, the observed
variables y (alpha wrapped) and its input memory h:

    u = sat(-k' (y, h)),

whose gains k maximise the return, in the learned model, of a greedy trial from the task's start
(and, with `linear_noisy_trials`, the mean with trials under the next real trial's exploration
noise, common random numbers for every candidate), by Nelder-Mead; each evaluation is a compiled
imagined rollout, which never calls the simulator. The actor takes a candidate as its value at
each RBF centre,

    vartheta_i = sat(-k' c_i)   or, with `learner.linear_centres = "linear"`,   vartheta_i = -k' c_i,

which, the features being normalised (Eq. 2.1.20), interpolates it between the centres: the second
exactly (the policy's own saturation, Eq. 2.1.19, does the rest), the first softer near saturation.
How mbac uses it (when, and how a real trial tests it) is in rl/learners/mbac/.

Why: on the link-only task with one input memory, Algorithm 1's exploration gradient can settle
on a rolling equilibrium (the link leaning, the wheel rolling at a held input) that costs little
a step but much over a trial, while a linear feedback of the same inputs regulates, and the
preset's own grid can hold it as centre values. The learned model and the critic reproduce the
equilibrium, and even the discounted objective prefers leaving it: it is a local optimum of the
actor, which a search over a small global class in the model can step over (the figures, and
what it gained and lost: docs/mbac.md, item 11).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.optimize import minimize

from segctl.compiled import kernel
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.kernel.input_compensation import NO_COMPENSATION, compensated_input
from segctl.rl.kernel.wheel_integral import integral_input
from segctl.rl.kernel.learned_model import LearnedModel, filter_input, model_step, model_step_work
from segctl.rl.kernel.records import PlantRecord
from segctl.rl.kernel.updates import saturate
from segctl.segway.angles import wrap_angle
from segctl.segway.parameters import STATE_NAMES
from segctl.segway.plant import applied_input
from segctl.segway.reward import observe, quadratic_reward_into

if TYPE_CHECKING:
    from segctl.rl.kernel.actor_critic import ActorCritic

_CUT_COST = 1e3
"""What each step an imagined rollout did not run (it left the model's trust box) adds to the cost:
more than any step's reward, so a rollout that stays in the box always beats one that does not."""


@kernel
def linear_feedback_cost(
    gains: np.ndarray, start: np.ndarray, plant: PlantRecord, model: LearnedModel, exploration: np.ndarray,
    delay: int = 0, compensation: np.ndarray = NO_COMPENSATION, wheel_integral: float = 0.0,
) -> float:
    """-(return) of u_k = sat(sat(-k'(y_k, h_k)) + Delta u_k) over plant.steps in the learned model from
    `start` (Eq. 2.1.15's exploration, `exploration[k]`), plus _CUT_COST for each step not run where the
    rollout leaves the model's trust box. With `delay`, each input reaches the model that many samples
    late (mbac's `learner.model_delay`; at rest before the first); with a `compensation`, the model and the
    reward get its command of u (rl/kernel/input_compensation.py), and with a `wheel_integral` g of
    u - g s (rl/kernel/wheel_integral.py), as in a real trial."""
    delay_line = np.zeros(delay)
    x = start.copy()
    work = model_step_work(plant, model)
    model_grid = model.grid
    observed = np.empty(plant.observed.shape[0])
    memory = np.zeros(plant.memory_poles.shape[0])
    scratch = np.empty(plant.observed.shape[0])
    compensating = compensation[0] > 0.0
    integrating, wheel_sum = wheel_integral != 0.0, 0.0
    cost = 0.0
    for k in range(plant.steps):
        observe(x, plant.observed, observed)
        drive = 0.0
        for j in range(observed.shape[0]):
            drive += gains[j] * observed[j]
        for j in range(memory.shape[0]):
            drive += gains[observed.shape[0] + j] * memory[j]
        u = saturate(saturate(-drive, plant.u_max) + exploration[k], plant.u_max)
        filter_input(memory, plant.memory_poles, u)
        shaped = integral_input(u, wheel_integral, wheel_sum, plant.u_max) if integrating else u
        command = compensated_input(shaped, compensation, plant.u_max) if compensating else shaped
        if integrating:
            wheel_sum += x[3]
        acting = applied_input(command, k, delay_line, 0.0, plant.u_max) if delay > 0 else command
        if not model_step(x, acting, plant, model, model_grid, work):
            return cost + _CUT_COST * (plant.steps - k)
        cost -= quadratic_reward_into(x, command, plant.observed, plant.state_weights, plant.input_weight, scratch)
    return cost


def design_cost(gains: np.ndarray, start: np.ndarray, plant: PlantRecord, model: LearnedModel,
                explorations: np.ndarray, delay: int = 0, compensation: np.ndarray = NO_COMPENSATION,
                wheel_integral: float = 0.0) -> float:
    """The mean of `linear_feedback_cost` over the rows of `explorations` (the same sequences for every
    candidate: common random numbers, so the search sees the gains' effect, not the draws')."""
    return float(np.mean([linear_feedback_cost(gains, start, plant, model, row, delay, compensation, wheel_integral)
                          for row in explorations]))


class LinearDesign(NamedTuple):
    gains: np.ndarray
    model_return: float  # minus the candidate's `design_cost` in the model


def linear_design(
    start_gains: list[np.ndarray], start: np.ndarray, plant: PlantRecord, model: LearnedModel, restarts: int,
    explorations: np.ndarray, rng: np.random.Generator, delay: int = 0, compensation: np.ndarray = NO_COMPENSATION,
    wheel_integral: float = 0.0,
) -> LinearDesign:
    """The best gains by `design_cost` (over the rows of `explorations`) found by Nelder-Mead from each of
    `start_gains` and from `restarts` random scalings of the first (each gain times exp(N(0, 1)))."""
    size = plant.observed.shape[0] + plant.memory_poles.shape[0]
    if not start_gains or any(np.shape(gains) != (size,) for gains in start_gains):
        raise ValueError(f"linear_design needs starts of one gain per observed variable and memory ({size})")
    if explorations.ndim != 2 or explorations.shape[1] < plant.steps or not len(explorations):
        raise ValueError(f"linear_design needs exploration sequences of {plant.steps} steps or more")
    first = np.asarray(start_gains[0], dtype=np.float64)
    starts = [np.asarray(g, dtype=np.float64) for g in start_gains]
    starts += [first * np.exp(rng.normal(0.0, 1.0, size)) for _ in range(restarts)]
    arguments = (start, plant, model, explorations, delay, compensation, wheel_integral)
    best_gains, best_cost = first, design_cost(first, *arguments)
    for gains in starts:
        found = minimize(design_cost, gains, args=arguments, method="Nelder-Mead",
                         options={"maxfev": 400, "xatol": 1e-4, "fatol": 1e-6})
        if found.fun < best_cost:
            best_gains, best_cost = np.asarray(found.x), float(found.fun)
    return LinearDesign(best_gains, -best_cost)


IDENTIFIED_ANGLE = 0.8
"""rad: `identified_lqr` fits the transitions from |alpha| below this, as the identification recipe does
(rl/policies/sysid.py's DEFAULT_FIT_ANGLE)."""


def identified_lqr(gram: np.ndarray, cross: np.ndarray, plant: PlantRecord, delay: int = 0,
                   wheel_angle: int | None = None) -> np.ndarray | None:
    """Gains, as a linear design (zero on the input memory), of the discrete LQR (the reward's Q and P) of the
    linear model y+ = A y + b u fitted by least squares to the statistics `gram`, `cross` of z = (y, u) and
    y+ (`identify`): the identification recipe's controller (rl/policies/sysid.py) on mbac's own real
    transitions. With `delay` the design's state carries the inputs on their way (u the input that acted)
    and the static feedback keeps its gains on y. None before the fit is determined or where the Riccati
    equation has no solution. `wheel_angle`: as `identified_model`'s."""
    dims, memories = plant.observed.shape[0], plant.memory_poles.shape[0]
    fitted = identified_model(gram, cross, wheel_angle)
    if fitted is None:
        return None
    gain = finite_lqr(*fitted, plant.state_weights, plant.input_weight, delay)
    return None if gain is None else np.concatenate([gain[:dims], np.zeros(memories)])


def identified_model(gram: np.ndarray, cross: np.ndarray,
                     wheel_angle: int | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(A, b) of y+ = A y + b u by least squares from `identify`'s statistics; None before it is determined.

    With `wheel_angle` (beta's place among the observed variables) the fit takes what a wheel on flat ground
    is: no variable's change depends on the wheel's angle, and the angle moves only by its own change, so
    A's column for it is fixed to the unit vector (exactly so in the zero-order-hold model of Eq. 3.1.4,
    whose continuous A has a zero column there) and each row fits one parameter fewer from the few upright
    samples of a falling trial."""
    dims = cross.shape[1]
    kept = np.array([i for i in range(dims + 1) if i != wheel_angle])  # every regressor but a kinematic angle
    reduced = gram[np.ix_(kept, kept)]
    if np.linalg.matrix_rank(reduced) < len(kept):
        return None
    targets = cross[kept].copy()
    if wheel_angle is not None:
        targets[:, wheel_angle] -= gram[kept, wheel_angle]  # the angle's row fits its change, beta+ - beta
    theta = np.zeros((dims + 1, dims))
    theta[kept] = np.linalg.solve(reduced + 1e-9 * np.trace(reduced) * np.eye(len(kept)), targets)
    if wheel_angle is not None:
        theta[wheel_angle, wheel_angle] = 1.0
    return theta[:dims].T, theta[dims]


def kinematic_wheel_angle(plant: PlantRecord, kinematic: bool) -> int | None:
    """beta's place among the observed variables where `identified_model` is to take it as kinematic (the
    learner's `identified_wheel_angle`); None where it fits it as any variable, or beta is not observed."""
    places = np.where(plant.observed == STATE_NAMES.index("beta"))[0]
    return int(places[0]) if kinematic and len(places) else None


def finite_lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float, delay: int) -> np.ndarray | None:
    """control.py's `delayed_lqr`, or None where the Riccati equation has no (finite) solution."""
    from segctl.segway.control import delayed_lqr

    try:
        gain = delayed_lqr(a, b, q, r, delay)
    except (ValueError, np.linalg.LinAlgError):
        return None
    return gain if np.all(np.isfinite(gain)) else None


def identified_wheel_integral(gram: np.ndarray, cross: np.ndarray, plant: PlantRecord, delay: int,
                              wheel_weight: float, wheel_angle: int | None = None) -> float:
    """g of the integral action on the wheel (rl/kernel/wheel_integral.py): the gain on s, the measured wheel
    rates summed (s+ = s + beta_dot), of the discrete LQR of the identified model (`identified_model`) with its
    state widened by s, the reward's Q and P, and `wheel_weight` on the wheel's angle (the sample time times s);
    with `delay` as `identified_lqr`. 0 (none) before the fit is determined or where the Riccati equation has
    no solution. The plant's observed variables must hold beta_dot. `wheel_angle`: as `identified_model`'s."""
    fitted = identified_model(gram, cross, wheel_angle)
    if fitted is None:
        return 0.0
    a, b = fitted
    dims = a.shape[0]
    wheel = int(np.where(plant.observed == 3)[0][0])  # beta_dot's place among the observed variables
    widened_a, widened_b = np.zeros((dims + 1, dims + 1)), np.concatenate([b, [0.0]])
    widened_a[:dims, :dims], widened_a[dims, dims], widened_a[dims, wheel] = a, 1.0, 1.0
    q = np.zeros((dims + 1, dims + 1))
    q[:dims, :dims], q[dims, dims] = plant.state_weights, wheel_weight * plant.sample_time ** 2
    gain = finite_lqr(widened_a, widened_b, q, plant.input_weight, delay)
    return 0.0 if gain is None else float(gain[dims])


def identify(gram: np.ndarray, cross: np.ndarray, observations: np.ndarray, acted: np.ndarray) -> None:
    """Add a real trial's transitions from |alpha| < IDENTIFIED_ANGLE to `identified_lqr`'s statistics, in place:
    observations (N + 1, dims), alpha first and wrapped; acted (N,), the inputs that moved the plant."""
    near = np.abs(observations[:-1, 0]) < IDENTIFIED_ANGLE
    regressors = np.column_stack([observations[:-1], acted])[near]
    following = observations[1:][near]
    following_alpha = following[:, 0] - regressors[:, 0]
    following[:, 0] = regressors[:, 0] + np.arctan2(np.sin(following_alpha), np.cos(following_alpha))  # no wrap jump
    gram += regressors.T @ regressors
    cross += regressors.T @ following


def held_upright(states: np.ndarray, sample_time: float, window: float = 2.0, threshold: float = 0.1) -> bool:
    """|alpha| < threshold (wrapped) throughout some `window` seconds of a trial: it has balanced for a while."""
    steps = max(1, int(round(window / sample_time)))
    upright = np.abs(wrap_angle(states[:, 0])) < threshold
    run = 0
    for flag in upright:
        run = run + 1 if flag else 0
        if run >= steps:
            return True
    return False


def local_gains(grid: RbfGrid, actor: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """k of the affine fit u ~ b - k' x of the actor's output on a 5-point-per-axis grid of +-scales around
    zero: where a search for a linear feedback starts from the actor as it stands."""
    axes = [np.linspace(-s, s, 5) for s in scales]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(scales))
    outputs = np.array([grid.values_sparse(actor, p) for p in points])
    design = np.column_stack([np.ones(len(points)), points])
    coefficients, *_ = np.linalg.lstsq(design, outputs, rcond=None)
    return -coefficients[1:]


def centre_values(grid: RbfGrid, gains: np.ndarray, u_max: float, saturated: bool = True) -> np.ndarray:
    """vartheta_i = sat(-k' c_i) at every centre c_i, in the grid's flat order (the actor's); with `saturated`
    false, -k' c_i. Why both: the normalised features interpolate the centre values, so the second gives
    the actor's output sat(vartheta' phi(x)) = sat(-k' x), the design itself, while the first is softer
    wherever a centre within the features' reach is saturated: near the upright for stiff gains (a
    design whose centres two spacings out already exceed u_max acts there at about 80 % of its gains)."""
    centres = np.stack(np.meshgrid(*[grid.centres(d) for d in range(grid.dimensions)], indexing="ij"), axis=-1)
    values = -(centres.reshape(-1, grid.dimensions) @ gains)
    return np.clip(values, -u_max, u_max) if saturated else values


def actor_model_cost(
    learner: ActorCritic, actor: np.ndarray, model: LearnedModel, start: np.ndarray, explorations: np.ndarray,
    delay: int = 0,
) -> float:
    """`design_cost` of the RBF policy `actor` in the model: the mean over imagined trials with the rows of
    `explorations`, none of which learns."""
    steps = explorations.shape[1] - 1  # the trial's, or linear_start's longer horizon
    costs = []
    for row in explorations:
        trial = learner.imagined_trial(model, start, row, learn=False, actor=actor, delay=delay)
        costs.append(-trial.total_reward + _CUT_COST * (steps - trial.rewards.shape[0]))
    return float(np.mean(costs))
