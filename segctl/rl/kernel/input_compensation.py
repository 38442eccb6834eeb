"""A dead-zone inverse in front of the motor: the controller's side of mbac's `learner.compensate_dead_zone`.

A motor whose dead zone of band D takes V - sign(V) D from every command V outside the band (and
everything inside it) acts on a small command not at all: a feedback designed to make small
corrections leaves the link to drift until its command clears the band, and the wheel rolls in
the limit cycle that follows. The classic answer (Tao and Kokotovic, "Adaptive control of systems
with actuator and sensor nonlinearities", 1996) adds the band back in front of the motor. A sharp
inverse u + D sign(u) turns every sensor's noise around u = 0 into jumps of 2 D, so it is smoothed:

    command = sat(u + D tanh(u / w)),

with w (volts) how wide the transition is. The record is the array (D, w); D = 0 is no compensation,
and every trial without it runs as before, bit for bit (the branch is not taken).
"""

from __future__ import annotations

import math

import numpy as np

from segctl.compiled import kernel

NO_COMPENSATION = np.zeros(2)
"""(band, width) of no compensation. Writable, as every kernel array (numba types a read-only array apart)."""


@kernel
def compensated_input(u: float, compensation: np.ndarray, u_max: float) -> float:
    """sat(u + D tanh(u / w)) for compensation = (D, w); u itself where D <= 0."""
    band = compensation[0]
    if band <= 0.0:
        return u
    return min(max(u + band * math.tanh(u / compensation[1]), -u_max), u_max)


def check_compensation(compensation: np.ndarray) -> None:
    """ValueError unless `compensation` is (band >= 0, width > 0 where band > 0), finite: what the kernels read
    unchecked (band 0 is none, whatever its width)."""
    values = np.asarray(compensation)
    if values.shape != (2,) or not np.issubdtype(values.dtype, np.floating) or not np.isfinite(values).all():
        raise ValueError(f"an input compensation is two finite numbers (band, width), not {values.tolist()}")
    if values[0] < 0.0 or (values[0] > 0.0 and values[1] <= 0.0):
        raise ValueError(f"an input compensation needs band >= 0 and, with a band, width > 0; got {values.tolist()}")
