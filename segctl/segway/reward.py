"""The quadratic reward of thesis Eq. 3.1.6 over a chosen subset of the state."""

from __future__ import annotations

import math

import numpy as np

from segctl.compiled import kernel
from segctl.errors import InputError
from segctl.segway.parameters import STATE_NAMES


def observed_indices(observed: list[str] | tuple[str, ...]) -> np.ndarray:
    """Column indices in the full state of the observed variable names."""
    unknown = [name for name in observed if name not in STATE_NAMES]
    if unknown:
        raise InputError(f"unknown state variable(s) {unknown}; choose from {list(STATE_NAMES)}")
    if len(set(observed)) != len(observed):
        raise InputError(f"observed variables repeat: {list(observed)}")
    return np.array([STATE_NAMES.index(name) for name in observed], dtype=np.int64)


@kernel
def wrapped(value: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (value + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def observe(state: np.ndarray, indices: np.ndarray, out: np.ndarray) -> None:
    """The observed variables of a full state, with alpha wrapped to [-pi, pi)."""
    for j in range(indices.shape[0]):
        value = state[indices[j]]
        out[j] = wrapped(value) if indices[j] == 0 else value


@kernel
def quadratic_reward(next_state: np.ndarray, u: float, indices: np.ndarray, q: np.ndarray, p: float) -> float:
    """r(x_{k+1}, u_k) = -x_{k+1}' Q x_{k+1} - P u_k^2 (Eq. 3.1.6) on the observed, wrapped state."""
    return quadratic_reward_into(next_state, u, indices, q, p, np.empty(indices.shape[0]))


@kernel
def quadratic_reward_into(
    next_state: np.ndarray, u: float, indices: np.ndarray, q: np.ndarray, p: float, observed: np.ndarray
) -> float:
    """`quadratic_reward` with `observed` as its scratch (the learner's step allocates nothing)."""
    n = indices.shape[0]
    observe(next_state, indices, observed)
    cost = 0.0
    for i in range(n):
        for j in range(n):
            cost += observed[i] * q[i, j] * observed[j]
    return -cost - p * u * u


def weight_matrix(weights: list[float] | list[list[float]] | np.ndarray, size: int, name: str = "Q") -> np.ndarray:
    """Q from a diagonal (list) or a full matrix, checked against the observed size."""
    matrix = np.asarray(weights, dtype=np.float64)
    if matrix.ndim == 1:
        matrix = np.diag(matrix)
    if matrix.shape != (size, size):
        raise InputError(f"{name} must be {size} values (a diagonal) or a {size}x{size} matrix, got shape {matrix.shape}")
    return np.ascontiguousarray(matrix)
