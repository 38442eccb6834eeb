"""Normalised Gaussian RBF features on a grid (thesis Eq. 2.1.17 to 2.1.21), sparse and separable.

With a diagonal width matrix B, the Gaussian of Eq. 2.1.21 factors over dimensions:

    phi~_i(x) = prod_d exp(-(x_d - c_{d, i_d})^2 / (2 B_d))

and so does its normaliser (Eq. 2.1.20), because the grid is a Cartesian product:

    sum_j phi~_j(x) = prod_d sum_k exp(-(x_d - c_{d,k})^2 / (2 B_d)).

The normalised feature vector is therefore the outer product of one small normalised
vector per dimension. Only a few centres per dimension carry weight at any state, so the
learner uses the `active` centres nearest to x in each dimension: prod_d active_d
features (25 of 900, 625 of 810,000 for 5 per dimension) whose values equal the dense
Eq. 2.1.20 values exactly; the ones left out are each below the value of the sixth-
nearest centre (about 3e-3 of the largest for the thesis's widths).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

_NORMALISER_REACH = 12.0
"""Centres further than this many standard deviations add nothing to the normaliser in float64."""


@dataclass(frozen=True)
class RbfGrid:
    """A grid of `counts[d]` centres over [lows[d], highs[d]] with variances `widths[d]` (B's diagonal)."""

    lows: np.ndarray
    highs: np.ndarray
    counts: np.ndarray
    widths: np.ndarray
    active: np.ndarray

    @classmethod
    def build(
        cls, lows: list[float], highs: list[float], counts: list[int], widths: list[float], active: list[int]
    ) -> "RbfGrid":
        counts_arr = np.asarray(counts, dtype=np.int64)
        return cls(
            np.asarray(lows, dtype=np.float64),
            np.asarray(highs, dtype=np.float64),
            counts_arr,
            np.asarray(widths, dtype=np.float64),
            np.minimum(np.asarray(active, dtype=np.int64), counts_arr),
        )

    @property
    def dimensions(self) -> int:
        return len(self.counts)

    @property
    def size(self) -> int:
        """Number of features, prod_d counts[d]."""
        return int(np.prod(self.counts))

    @property
    def max_active(self) -> int:
        return int(np.prod(self.active))

    @property
    def spacings(self) -> np.ndarray:
        return np.where(self.counts > 1, (self.highs - self.lows) / np.maximum(self.counts - 1, 1), 1.0)

    @property
    def strides(self) -> np.ndarray:
        """Row-major strides of the flat feature index."""
        strides = np.ones(self.dimensions, dtype=np.int64)
        for d in range(self.dimensions - 2, -1, -1):
            strides[d] = strides[d + 1] * self.counts[d + 1]
        return strides

    def centres(self, dimension: int) -> np.ndarray:
        return np.linspace(self.lows[dimension], self.highs[dimension], int(self.counts[dimension]))

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays the compiled kernels take, in their order."""
        return self.lows, self.spacings, self.counts, self.widths, self.active, self.strides

    def sparse(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices, values) of the active normalised features at one observation."""
        indices = np.empty(self.max_active, dtype=np.int64)
        values = np.empty(self.max_active)
        scratch = np.empty((self.dimensions, int(self.active.max())))
        n = active_features(np.asarray(observation, dtype=np.float64), *self.kernel_arrays(), indices, values, scratch)
        return indices[:n], values[:n]

    def dense(self, observation: np.ndarray) -> np.ndarray:
        """The full feature vector of Eq. 2.1.20 and 2.1.21, computed directly (for tests, small grids)."""
        x = np.asarray(observation, dtype=np.float64)
        mesh = np.meshgrid(*(self.centres(d) for d in range(self.dimensions)), indexing="ij")
        exponent = np.zeros(self.size)
        for d in range(self.dimensions):
            exponent -= (x[d] - mesh[d].ravel()) ** 2 / (2.0 * self.widths[d])
        unnormalised = np.exp(exponent - exponent.max())  # Eq. 2.1.21, scaled to avoid underflow
        return unnormalised / unnormalised.sum()  # Eq. 2.1.20

    def values_sparse(self, weights: np.ndarray, observation: np.ndarray) -> float:
        indices, values = self.sparse(observation)
        return float(np.dot(weights[indices], values))


@njit(cache=True)
def dimension_factors(
    x: float, low: float, spacing: float, count: int, variance: float, active: int, out: np.ndarray
) -> int:
    """Normalised 1-D Gaussians of the `active` centres nearest x; returns the first centre's index.

    out[j] = exp(-(x - c_{s+j})^2 / (2 B)) / sum_k exp(-(x - c_k)^2 / (2 B)), the factor of
    dimension d in Eq. 2.1.20 and 2.1.21. Exponents are shifted by the largest, so states far
    outside the grid still give finite, normalised values.
    """
    position = (x - low) / spacing
    nearest = min(max(int(math.floor(position + 0.5)), 0), count - 1)
    start = min(max(nearest - active // 2, 0), count - active)
    reach = int(_NORMALISER_REACH * math.sqrt(variance) / spacing) + 1
    first = max(nearest - reach, 0)
    last = min(nearest + reach, count - 1)
    peak = -((x - (low + nearest * spacing)) ** 2) / (2.0 * variance)
    total = 0.0
    for k in range(first, last + 1):
        total += math.exp(-((x - (low + k * spacing)) ** 2) / (2.0 * variance) - peak)
    for j in range(active):
        centre = low + (start + j) * spacing
        out[j] = math.exp(-((x - centre) ** 2) / (2.0 * variance) - peak) / total
    return start


@njit(cache=True)
def active_features(
    x: np.ndarray,
    lows: np.ndarray,
    spacings: np.ndarray,
    counts: np.ndarray,
    variances: np.ndarray,
    active: np.ndarray,
    strides: np.ndarray,
    indices: np.ndarray,
    values: np.ndarray,
    scratch: np.ndarray,
) -> int:
    """Flat indices and values of the active features at x (their outer product); returns how many."""
    dims = x.shape[0]
    starts = np.empty(dims, dtype=np.int64)
    for d in range(dims):
        starts[d] = dimension_factors(x[d], lows[d], spacings[d], counts[d], variances[d], active[d], scratch[d])
    total = 1
    for d in range(dims):
        total *= active[d]
    counter = np.zeros(dims, dtype=np.int64)
    for n in range(total):
        index = 0
        value = 1.0
        for d in range(dims):
            index += (starts[d] + counter[d]) * strides[d]
            value *= scratch[d, counter[d]]
        indices[n] = index
        values[n] = value
        d = dims - 1  # advance the mixed-radix counter, last dimension fastest
        while d >= 0:
            counter[d] += 1
            if counter[d] < active[d]:
                break
            counter[d] = 0
            d -= 1
    return total


@njit(cache=True)
def linear_value(weights: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int) -> float:
    """theta' phi(x) over the active features (Eq. 2.1.18 and 2.1.19)."""
    total = 0.0
    for j in range(n):
        total += weights[indices[j]] * values[j]
    return total
