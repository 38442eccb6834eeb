"""A complementary filter of the link's angle: the controller's side of mbac's `learner.link_angle_filter`.

The realistic plant's link-angle sensor has noise of 0.01 rad (segway/plant.py), and a feedback that holds
the link upright multiplies it into the command: the learned policies' commands jitter by several times the
motor's dead band, which costs return. A balancing robot reads its tilt the classic way instead (Higgins,
"A comparison of complementary and Kalman filtering", 1975): the rate gyro, integrated, for what changes
fast, pulled towards the angle sensor for what changes slowly,

    a_k = c (a_{k-1} + dt w_k) + (1 - c) alpha_k,   a_0 = alpha_0,

with w the measured link rate, alpha the measured angle and c in [0, 1) the weight on the integrated gyro
(a time constant of c dt / (1 - c)). It needs no model. A gyro bias b leaves a steady offset of
c dt b / (1 - c) in a (0.0018 rad at c = 0.9, dt = 0.02 s, b = 0.01 rad/s). c = 0 is none: every trial
without it runs as before, bit for bit (the branch is not taken).

The policy reads a in place of the measured angle in every trial on the plant (real and greedy) and in the
policy file; the learner's data, the reward and the balance test stay on what the sensors report (mbac's
model reads a too with `learner.model_link_angle = "filtered"`: `filtered_link_angles`). Imagined trials run
in the model's exact state, where there is no sensor to filter.
"""

from __future__ import annotations

import math

import numpy as np

from segctl.compiled import kernel


@kernel
def filtered_link_angle(previous: float, measured_angle: float, measured_rate: float, weight: float,
                        sample_time: float) -> float:
    """a_k = c (a_{k-1} + dt w_k) + (1 - c) alpha_k for weight c."""
    return weight * (previous + sample_time * measured_rate) + (1.0 - weight) * measured_angle


def check_link_filter(weight: float) -> None:
    """ValueError unless the weight is in [0, 1): what the kernels read unchecked."""
    if not (math.isfinite(weight) and 0.0 <= weight < 1.0):
        raise ValueError(f"a link-angle filter's weight is in [0, 1), not {weight}")


def filtered_link_angles(sensed: np.ndarray, weight: float, sample_time: float) -> np.ndarray:
    """A copy of a trial's sensed states (one row per sample: alpha, beta, alpha_dot, beta_dot) with alpha
    replaced by the filter's a_k along it, a_0 = alpha_0: the angle the policy read."""
    check_link_filter(weight)
    if np.ndim(sensed) != 2 or np.shape(sensed)[1] != 4:
        raise ValueError("filtered_link_angles reads states of 4 variables by row, not an array of shape "
                         f"{np.shape(sensed)}")
    filtered = np.array(sensed, dtype=np.float64)
    for k in range(1, filtered.shape[0]):
        filtered[k, 0] = filtered_link_angle(filtered[k - 1, 0], sensed[k, 0], sensed[k, 2], weight, sample_time)
    return filtered
