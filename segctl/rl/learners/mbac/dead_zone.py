"""The dead zone mbac reads off its real trials (`learner.compensate_dead_zone`), for the inverse in front of
the motor: from the model's input breaks (`dead_zone_estimate = "breaks"`) or by a profile of a linear model
near the upright over candidate bands (`"profile"`, below `implied_dead_zone`), or the same profile with each
real trial its own linear model (`"trial-profile"`): each real trial is its own draw of the plant.

The model's input breaks fit an odd piecewise-linear map of the command (rl/kernel/learned_model.py):
above every break d_j its change is affine in u, g(u) = g(0) + b u + sum_j d_j c_j, and a dead zone of
band D, which acts as u - D there, makes that b (u - D). So the band the model implies is what the
affine part above the breaks has lost at full input, D = (b u_max - (g(u_max) - g(0))) / b, taken at the
upright (where the controller's small commands matter), least squares over the predicted variables
and the mean of both signs of u. The learner is not told the plant's dead zone: it reads this off
its own fit of every real transition, commands and all (the commands, not the policy's outputs,
are what the model is fitted to, so a compensation in place does not change what it sees).
"""

from __future__ import annotations

import numpy as np

from segctl.rl.kernel.learned_model import LearnedModel, model_features, model_step_work, predicted_change
from segctl.rl.kernel.records import PlantRecord
from segctl.rl.learners.mbac.linear_start import IDENTIFIED_ANGLE


def implied_dead_zone(model: LearnedModel, plant: PlantRecord) -> float:
    """The dead zone's band the model's input map implies at the upright, within [0, the widest break]; 0
    without breaks, or where no input lies above them (nothing then to read it from)."""
    breaks = model.input_breaks
    if breaks.shape[0] == 0 or breaks[-1] >= plant.u_max:
        return 0.0
    work = model_step_work(plant, model)
    dims = model.low.shape[0]
    upright = np.zeros(dims)
    n = model_features(upright, np.zeros(model.hidden_start.shape[0]), model.grid, work.indices, work.values,
                       work.scratch, work.starts)

    def change(u: float) -> np.ndarray:
        out = np.empty(dims)
        predicted_change(model.weights, work.indices, work.values, n, u, out, breaks)
        return out

    rest, bands = change(0.0), []
    for sign in (1.0, -1.0):
        full, middle = sign * plant.u_max, sign * 0.5 * (breaks[-1] + plant.u_max)
        slope = (change(full) - change(middle)) / (full - middle)
        lost = slope * full - (change(full) - rest)  # b * sign * D per variable
        power = float(slope @ slope)
        if power > 0.0:
            bands.append(sign * float(slope @ lost) / power)
    return float(np.clip(np.mean(bands), 0.0, breaks[-1])) if bands else 0.0


PROFILE_CANDIDATES = 51
"""`dead_zone_estimate = "profile"`: bands tried, evenly from 0 to PROFILE_WIDEST of u_max (0.5 V steps of
the 25 V motor at u_max = 5)."""
PROFILE_WIDEST = 0.1
"""The widest band tried, as a fraction of u_max: a tenth of full input (the battery's 1.5 V dead zone is 6 %)."""


def profile_bands(u_max: float) -> np.ndarray:
    """The candidate bands of `dead_zone_estimate = "profile"`, in the input's units."""
    return np.linspace(0.0, PROFILE_WIDEST * u_max, PROFILE_CANDIDATES)


def dead_zone_output(u: np.ndarray, band: float) -> np.ndarray:
    """What a motor behind a dead zone of `band` makes of the commands u: u - sign(u) band outside it, 0 inside
    (segway/plant.py's dead zone, in the input's units)."""
    return np.where(np.abs(u) > band, u - band * np.sign(u), 0.0)


def profile_regressors(observations: np.ndarray, acted: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray]:
    """The profile's linear model of a trial near the upright, x_{k+1} - x_k ~ [x_k, x_k - x_{k-1},
    dz(a_k), dz(a_{k-1}), 1] w, with a the inputs that acted and dz the dead zone of `band`: the state,
    its last change and the input before the one that acted, for a delayed input and a differenced rate
    (mbac's realistic preset reads the same). (regressors, targets) of the transitions from |alpha| <
    IDENTIFIED_ANGLE, as the identified LQR's; observations (N + 1, dims), alpha first and wrapped; acted (N,)."""
    previous = np.vstack([observations[:1], observations[:-2]])
    before = np.concatenate([[0.0], acted[:-1]])
    change, last = observations[1:] - observations[:-1], observations[:-1] - previous
    for difference in (change, last):
        difference[:, 0] = np.arctan2(np.sin(difference[:, 0]), np.cos(difference[:, 0]))  # no wrap jump
    regressors = np.column_stack([observations[:-1], last, dead_zone_output(acted, band),
                                  dead_zone_output(before, band), np.ones(acted.shape[0])])
    near = np.abs(observations[:-1, 0]) < IDENTIFIED_ANGLE
    return regressors[near], change[near]


def profile_statistics_shapes(dims: int) -> dict[str, tuple[int, ...]]:
    """The least-squares statistics of every candidate band, and the targets' sums of squares."""
    columns = 2 * dims + 3
    return {"mbac_dead_zone_gram": (PROFILE_CANDIDATES, columns, columns),
            "mbac_dead_zone_cross": (PROFILE_CANDIDATES, columns, dims), "mbac_dead_zone_squares": (dims,)}


def add_to_profile(store: dict[str, np.ndarray], observations: np.ndarray, acted: np.ndarray, u_max: float) -> None:
    """Add a real trial's transitions near the upright to every candidate band's statistics, in place."""
    for i, band in enumerate(profile_bands(u_max)):
        regressors, targets = profile_regressors(observations, acted, float(band))
        store["mbac_dead_zone_gram"][i] += regressors.T @ regressors
        store["mbac_dead_zone_cross"][i] += regressors.T @ targets
        if i == 0:
            store["mbac_dead_zone_squares"] += np.sum(targets ** 2, axis=0)


def statistics_shapes(estimate: str, dims: int) -> dict[str, tuple[int, ...]]:
    """The statistics a profiled estimate keeps between trials ("profile" or "trial-profile"); none for
    "breaks", which reads the band off the model itself."""
    if estimate == "profile":
        return profile_statistics_shapes(dims)
    return trial_profile_shapes(dims) if estimate == "trial-profile" else {}


def profiled_dead_zone(store: dict[str, np.ndarray], u_max: float, ridge: float = 1e-6) -> float:
    """The band whose linear model fits the real transitions near the upright best: the maximum of the
    profile likelihood sum_j log SSE_j(D) (independent Gaussian errors, one variance per predicted
    variable, each profiled out). Why not the input breaks' estimate: it extrapolates the map's slope above
    the widest break down to zero, and the small commands that balance mostly lie below the first. 0 until
    the transitions are three times the regressors (nothing yet to tell the bands apart)."""
    grams, crosses, squares = store["mbac_dead_zone_gram"], store["mbac_dead_zone_cross"], store["mbac_dead_zone_squares"]
    columns = grams.shape[1]
    if grams[0, -1, -1] < 3 * columns:  # the constant's own entry counts the transitions
        return 0.0
    residuals = np.empty((grams.shape[0], squares.shape[0]))
    for i, (gram, cross) in enumerate(zip(grams, crosses)):
        weights = np.linalg.solve(gram + ridge * np.eye(columns), cross)
        residuals[i] = squares - 2 * np.sum(weights * cross, axis=0) + np.sum(weights * (gram @ weights), axis=0)
    return best_band(residuals, u_max)


def best_band(residuals: np.ndarray, u_max: float) -> float:
    """The candidate band of the least sum_j log SSE_j(D), residuals (candidates, predicted variables): the
    profile likelihood's maximum, both profiles'."""
    scores = np.sum(np.log(np.maximum(residuals, 1e-300)), axis=1)
    return float(profile_bands(u_max)[int(np.argmin(scores))])


def trial_profile_shapes(dims: int) -> dict[str, tuple[int, ...]]:
    """`"trial-profile"`'s statistics: every candidate band's residual sums of squares over the trials so far."""
    return {"mbac_dead_zone_residuals": (PROFILE_CANDIDATES, dims)}


def add_trial_to_profile(store: dict[str, np.ndarray], observations: np.ndarray, acted: np.ndarray,
                         u_max: float) -> None:
    """Fit a real trial's transitions near the upright by their own linear model at every candidate band and
    add its residuals, in place: each real trial is its own draw of the plant (its parameters, its gyro
    bias), and one model pooled over draws reads the band short where the trials' policies differ, as mbac's
    do. A trial of under three transitions per regressor near the upright adds nothing."""
    for i, band in enumerate(profile_bands(u_max)):
        regressors, targets = profile_regressors(observations, acted, float(band))
        if regressors.shape[0] < 3 * regressors.shape[1]:
            return
        weights = np.linalg.lstsq(regressors, targets, rcond=None)[0]
        store["mbac_dead_zone_residuals"][i] += np.sum((targets - regressors @ weights) ** 2, axis=0)


def trial_profiled_dead_zone(store: dict[str, np.ndarray], u_max: float) -> float:
    """The band of `"trial-profile"`: the profile likelihood's maximum over the trials' own models (their
    noise one variance per predicted variable); 0 until a trial has added its residuals."""
    residuals = store["mbac_dead_zone_residuals"]
    return best_band(residuals, u_max) if np.any(residuals > 0.0) else 0.0
