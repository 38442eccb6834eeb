"""The dead zone mbac's model implies (`learner.compensate_dead_zone`), for the inverse in front of the motor.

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
