"""The steps of Algorithm 1, one compiled function per equation, shared by every learner.

    delta_k    = r_k + gamma V(x_k) - V(x_{k-1})                            (Eq. 2.1.10)
    e_k        = lambda gamma e_{k-1} + phi(x_{k-1})                         (Eq. 2.1.12)
    theta_k    = theta_{k-1} + alpha_c delta_k e_k                           (Eq. 2.1.13)
    u_k        = sat(pi(x_k) + Delta u_k)                                     (Eq. 2.1.15)
    vartheta_k = vartheta_{k-1} + alpha_a delta_k Delta u_{k-1} phi(x_{k-1})  (Eq. 2.1.16)

The trace is truncated: it keeps the last `window` feature vectors, the ones whose weight
(lambda gamma)^age is at least the config's `trace_tolerance`, and applies the decay when
it reads them, so e_k is never stored as a dense vector.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class Trace(NamedTuple):
    """The truncated eligibility trace: a ring of the last `window` sparse feature vectors."""

    indices: np.ndarray  # (window, max_active) int64
    values: np.ndarray  # (window, max_active)
    sizes: np.ndarray  # (window,) int64: features stored in each slot
    cursor: np.ndarray  # int64[2]: newest slot, slots filled


@njit(cache=True)
def empty_trace(window: int, max_active: int) -> Trace:
    return Trace(
        np.empty((window, max_active), dtype=np.int64), np.empty((window, max_active)),
        np.zeros(window, dtype=np.int64), np.zeros(2, dtype=np.int64),
    )


@njit(cache=True)
def td_error(reward: float, discount: float, value: float, previous_value: float) -> float:
    """delta_k = r_k + gamma V(x_k) - V(x_{k-1}) (Eq. 2.1.10)."""
    return reward + discount * value - previous_value


@njit(cache=True)
def push_trace(trace: Trace, indices: np.ndarray, values: np.ndarray, n: int) -> None:
    """e_k = lambda gamma e_{k-1} + phi(x_{k-1}) (Eq. 2.1.12): phi(x_{k-1}) becomes the newest entry."""
    window = trace.sizes.shape[0]
    head = (trace.cursor[0] + 1) % window
    trace.cursor[0] = head
    trace.cursor[1] = min(trace.cursor[1] + 1, window)
    trace.sizes[head] = n
    for j in range(n):
        trace.indices[head, j] = indices[j]
        trace.values[head, j] = values[j]


@njit(cache=True)
def critic_trace_update(critic: np.ndarray, trace: Trace, step: float, decay: float) -> None:
    """theta_k = theta_{k-1} + alpha_c delta_k e_k (Eq. 2.1.13); `step` is alpha_c delta_k, decay lambda gamma."""
    window = trace.sizes.shape[0]
    head = trace.cursor[0]
    weight = step
    for age in range(trace.cursor[1]):
        slot = (head - age) % window
        for j in range(trace.sizes[slot]):
            critic[trace.indices[slot, j]] += weight * trace.values[slot, j]
        weight *= decay


@njit(cache=True)
def saturate(u: float, u_max: float) -> float:
    """sat(u): the input clipped to [-u_max, u_max]."""
    return min(max(u, -u_max), u_max)


@njit(cache=True)
def explore(policy: float, noise: float, u_max: float) -> tuple[float, float]:
    """u_k = sat(pi(x_k) + Delta u_k) (Eq. 2.1.15), and the exploration actually applied, u_k - pi(x_k).

    `policy` is already saturated, so a saturated input teaches the actor nothing it cannot do.
    """
    u = saturate(policy + noise, u_max)
    return u, u - policy


@njit(cache=True)
def add_features(weights: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """weights = weights + step phi(x), over the active features: the shape of every update below."""
    if step != 0.0:
        for j in range(n):
            weights[indices[j]] += step * values[j]


@njit(cache=True)
def actor_exploration_update(actor: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """vartheta_k = vartheta_{k-1} + alpha_a delta_k Delta u_{k-1} phi(x_{k-1}) (Eq. 2.1.16); `step` is the scalar."""
    add_features(actor, indices, values, n, step)


@njit(cache=True)
def critic_td0_update(critic: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """theta = theta + alpha_c delta phi(x): Eq. 2.1.13 with lambda = 0 (a replayed transition has no trace)."""
    add_features(critic, indices, values, n, step)
