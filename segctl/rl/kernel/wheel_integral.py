"""Integral action on the wheel: the controller's side of mbac's `learner.wheel_integral`.

A rate gyro's bias b on the link rate shifts the equilibrium of any static feedback of what the sensors
report: the feedback holds the measured rates at zero, so the true wheel rate settles where the gains
balance b, and the segway rolls away at a constant speed (about 0.075 rad/s for the observer LQR on the
realistic plant without its dead zone: docs/realistic-plant.md). The wheel's encoder has no bias: the
sum of its measured rates is its angle (counts), and a term on that sum takes the equilibrium's wheel
rate to zero whatever the bias, the classic integral action of a PI outer loop:

    command = sat(u - g s_k),  s_k = the measured wheel rates summed over the steps before k,

with g the integral's gain per sample (from an LQR of the state widened by s; mbac: its identified
linear model's). g = 0 is none, and every trial without it runs as before, bit for bit (the branch is
not taken). The learner's exploration, memory and actor stay on u: the integral is part of the loop
the actor learns in, as the motor is.
"""

from __future__ import annotations

import math

from segctl.compiled import kernel


@kernel
def integral_input(u: float, gain: float, wheel_sum: float, u_max: float) -> float:
    """sat(u - g s) for the gain g and the measured wheel rates' sum s."""
    return min(max(u - gain * wheel_sum, -u_max), u_max)


def check_wheel_integral(gain: float) -> None:
    """ValueError unless the gain is a finite number: what the kernels read."""
    if not math.isfinite(gain):
        raise ValueError(f"a wheel integral's gain is a finite number, not {gain}")
