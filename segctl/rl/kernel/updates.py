"""The steps of Algorithm 1, one compiled function per equation, shared by every learner.

    delta_k    = r_k + gamma V(x_k) - V(x_{k-1})                            (Eq. 2.1.10)
    e_k        = lambda gamma e_{k-1} + phi(x_{k-1})                         (Eq. 2.1.12)
    theta_k    = theta_{k-1} + alpha_c delta_k e_k                           (Eq. 2.1.13)
    u_k        = sat(pi(x_k) + Delta u_k)                                     (Eq. 2.1.15)
    vartheta_k = vartheta_{k-1} + alpha_a delta_k Delta u_{k-1} phi(x_{k-1})  (Eq. 2.1.16)

The trace is truncated: it keeps the last `window` feature vectors, the ones whose weight
(lambda gamma)^age is at least the config's `trace_tolerance`, and applies the decay when
it reads them, so e_k is never stored as a dense vector.

Two exact ways to apply Eq. 2.1.13 (`learning.trace_update`):
- "direct": every step adds alpha_c delta_k (lambda gamma)^age phi_j to theta for every entry:
  window x active weights a step (37 x 625 for the full state);
- "pending" (default): each entry j keeps its coefficient c_j = sum alpha_c delta_k (lambda gamma)^age
  and is added to theta once, when it leaves the window (or the trial ends). Meanwhile
  theta_k = theta_applied + sum_j c_j phi_j, so

      V(x) = theta_applied' phi(x) + sum_j c_j phi_j' phi(x),
      phi_j' phi(x) = prod_d f_{j,d}' f_d(x)          (the features are separable, Eq. 2.1.20),

  one dot product of two `active`-vectors per dimension and entry instead of a weight update
  per feature: window + active operations a step, plus window x dims x active per value.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from segctl.compiled import kernel
from segctl.rl.kernel.features import linear_value


class Trace(NamedTuple):
    """The truncated eligibility trace: a ring of the last `window` sparse feature vectors."""

    indices: np.ndarray  # (window, max_active) int64
    values: np.ndarray  # (window, max_active)
    sizes: np.ndarray  # (window,) int64: features stored in each slot
    cursor: np.ndarray  # int64[2]: newest slot, slots filled
    starts: np.ndarray  # (window, dims) int64: each entry's window start per dimension
    factors: np.ndarray  # (window, dims, widest): its separable factors
    pending: np.ndarray  # (window,): c_j, not yet in theta ("pending" updates)


@kernel
def older_slot(slot: int, window: int) -> int:
    """The ring's slot one step older than `slot` (a branch, not a modulo: this runs every entry every step)."""
    return slot - 1 if slot > 0 else window - 1


@kernel
def empty_trace(window: int, max_active: int, dims: int, widest: int) -> Trace:
    return Trace(
        np.empty((window, max_active), dtype=np.int64), np.empty((window, max_active)),
        np.zeros(window, dtype=np.int64), np.zeros(2, dtype=np.int64),
        np.zeros((window, dims), dtype=np.int64), np.zeros((window, dims, widest)), np.zeros(window),
    )


@kernel
def pending_gradient(
    trace: Trace, starts: np.ndarray, factors: np.ndarray, slopes: np.ndarray, active: np.ndarray,
    gradient: np.ndarray, dots_scratch: np.ndarray,
) -> None:
    """Add d/dx sum_j c_j prod_d f_{j,d}' f_d(x) = sum_j c_j (f_{j,d}' f_d'(x)) prod_{e != d} (f_{j,e}' f_e(x)).
    `dots_scratch` is (2, dims)."""
    window = trace.sizes.shape[0]
    dims = starts.shape[0]
    dots = dots_scratch[0]
    slope_dots = dots_scratch[1]
    slot = trace.cursor[0]
    for _ in range(trace.cursor[1]):
        if trace.pending[slot] == 0.0:
            slot = older_slot(slot, window)
            continue
        for d in range(dims):
            offset = starts[d] - trace.starts[slot, d]
            dots[d] = 0.0
            slope_dots[d] = 0.0
            for a in range(max(0, offset), min(active[d], active[d] + offset)):
                dots[d] += trace.factors[slot, d, a] * factors[d, a - offset]
                slope_dots[d] += trace.factors[slot, d, a] * slopes[d, a - offset]
        for d in range(dims):
            term = trace.pending[slot] * slope_dots[d]
            for e in range(dims):
                if e != d:
                    term *= dots[e]
            gradient[d] += term
        slot = older_slot(slot, window)


@kernel
def td_error(reward: float, discount: float, value: float, previous_value: float) -> float:
    """delta_k = r_k + gamma V(x_k) - V(x_{k-1}) (Eq. 2.1.10)."""
    return reward + discount * value - previous_value


@kernel
def push_trace(
    trace: Trace, indices: np.ndarray, values: np.ndarray, n: int, starts: np.ndarray, factors: np.ndarray,
    critic: np.ndarray,
) -> None:
    """e_k = lambda gamma e_{k-1} + phi(x_{k-1}) (Eq. 2.1.12): phi(x_{k-1}) becomes the newest entry.

    The entry it replaces has left the window: its pending coefficient goes into theta now.
    """
    window = trace.sizes.shape[0]
    head = trace.cursor[0] + 1 if trace.cursor[0] + 1 < window else 0
    # Until the ring is full, `head` is a slot never filled this trial (no features, nothing pending):
    # applying it changes nothing, and doing so unconditionally keeps `critic` out of a branch, where
    # the compiled step would pay reference counts for it.
    apply_entry(critic, trace, head)
    trace.cursor[0] = head
    trace.cursor[1] = min(trace.cursor[1] + 1, window)
    trace.sizes[head] = n
    for j in range(n):
        trace.indices[head, j] = indices[j]
        trace.values[head, j] = values[j]
    for d in range(starts.shape[0]):
        trace.starts[head, d] = starts[d]
        for a in range(factors.shape[1]):
            trace.factors[head, d, a] = factors[d, a]
    trace.pending[head] = 0.0


@kernel
def apply_entry(critic: np.ndarray, trace: Trace, slot: int) -> None:
    """theta += c_j phi_j for one entry, which then holds nothing pending (`add_features` on the
    entry's row, read in place: a row view would cost reference counts every step). With c_j = 0
    it adds +0 to each weight, which changes none (no weight is -0: they start at +0 and are sums)."""
    step = trace.pending[slot]
    for j in range(trace.sizes[slot]):
        critic[trace.indices[slot, j]] += step * trace.values[slot, j]
    trace.pending[slot] = 0.0


@kernel
def flush_trace(critic: np.ndarray, trace: Trace) -> None:
    """Every pending coefficient into theta (at the end of a trial): theta is then complete."""
    window = trace.sizes.shape[0]
    slot = trace.cursor[0]
    for _ in range(trace.cursor[1]):
        apply_entry(critic, trace, slot)
        slot = older_slot(slot, window)


@kernel
def accumulate_pending(trace: Trace, step: float, decay: float) -> None:
    """Eq. 2.1.13 without touching theta: c_j += alpha_c delta_k (lambda gamma)^age_j."""
    window = trace.sizes.shape[0]
    weight = step
    slot = trace.cursor[0]
    for _ in range(trace.cursor[1]):
        trace.pending[slot] += weight
        weight *= decay
        slot = older_slot(slot, window)


@kernel
def separable_dot(trace: Trace, slot: int, starts: np.ndarray, factors: np.ndarray, active: np.ndarray) -> float:
    """phi_j' phi(x) = prod_d f_{j,d}' f_d(x), each factor a dot product over the two windows' overlap."""
    product = 1.0
    for d in range(starts.shape[0]):
        offset = starts[d] - trace.starts[slot, d]  # x's window starts this many centres later
        total = 0.0
        for a in range(max(0, offset), min(active[d], active[d] + offset)):
            total += trace.factors[slot, d, a] * factors[d, a - offset]
        if total == 0.0:
            return 0.0
        product *= total
    return product


@kernel
def pending_value(
    trace: Trace, starts: np.ndarray, factors: np.ndarray, active: np.ndarray, products: np.ndarray
) -> float:
    """sum_j c_j phi_j' phi(x): what the pending coefficients add to V(x) (Eq. 2.1.18's theta_k' phi(x)
    is theta_applied' phi(x) plus this). Keeps each entry's phi_j' phi(x) in products[slot]: the next
    step needs V of this same x again, with the same entries (and one new one, `keep_newest_product`)."""
    window = trace.sizes.shape[0]
    total = 0.0
    slot = trace.cursor[0]
    for _ in range(trace.cursor[1]):
        product = separable_dot(trace, slot, starts, factors, active)
        products[slot] = product
        if trace.pending[slot] != 0.0:
            total += trace.pending[slot] * product
        slot = older_slot(slot, window)
    return total


@kernel
def pending_value_kept(trace: Trace, products: np.ndarray) -> float:
    """`pending_value` of the x whose products were kept a step before: the same sum, term for term."""
    window = trace.sizes.shape[0]
    total = 0.0
    slot = trace.cursor[0]
    for _ in range(trace.cursor[1]):
        if trace.pending[slot] != 0.0:
            total += trace.pending[slot] * products[slot]
        slot = older_slot(slot, window)
    return total


@kernel
def keep_newest_product(
    trace: Trace, starts: np.ndarray, factors: np.ndarray, active: np.ndarray, products: np.ndarray
) -> None:
    """products[newest] = phi_newest' phi(x), after `push_trace` put a new entry where the oldest was."""
    head = trace.cursor[0]
    products[head] = separable_dot(trace, head, starts, factors, active)


@kernel
def critic_trace_update(critic: np.ndarray, trace: Trace, step: float, decay: float) -> None:
    """theta_k = theta_{k-1} + alpha_c delta_k e_k (Eq. 2.1.13); `step` is alpha_c delta_k, decay lambda gamma."""
    window = trace.sizes.shape[0]
    slot = trace.cursor[0]
    weight = step
    for _ in range(trace.cursor[1]):
        for j in range(trace.sizes[slot]):
            critic[trace.indices[slot, j]] += weight * trace.values[slot, j]
        weight *= decay
        slot = older_slot(slot, window)


@kernel
def saturate(u: float, u_max: float) -> float:
    """sat(u): the input clipped to [-u_max, u_max]."""
    return min(max(u, -u_max), u_max)


@kernel
def explore(policy: float, noise: float, u_max: float) -> tuple[float, float]:
    """u_k = sat(pi(x_k) + Delta u_k) (Eq. 2.1.15), and the exploration actually applied, u_k - pi(x_k).

    `policy` is already saturated, so a saturated input teaches the actor nothing it cannot do.
    """
    u = saturate(policy + noise, u_max)
    return u, u - policy


@kernel
def add_features(weights: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """weights = weights + step phi(x), over the active features: the shape of every update below."""
    if step != 0.0:
        for j in range(n):
            weights[indices[j]] += step * values[j]


@kernel
def actor_exploration_update(actor: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """vartheta_k = vartheta_{k-1} + alpha_a delta_k Delta u_{k-1} phi(x_{k-1}) (Eq. 2.1.16); `step` is the scalar."""
    add_features(actor, indices, values, n, step)


@kernel
def critic_td0_update(critic: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """theta = theta + alpha_c delta phi(x): Eq. 2.1.13 with lambda = 0 (a replayed transition has no trace)."""
    add_features(critic, indices, values, n, step)
