"""Normalised Gaussian RBF features on a grid (thesis Eq. 2.1.17 to 2.1.21), sparse and separable.

With a diagonal width matrix B, the Gaussian of Eq. 2.1.21 factors over dimensions:

    phi~_i(x) = prod_d exp(-(x_d - c_{d, i_d})^2 / (2 B_d))

and so does its normaliser (Eq. 2.1.20), because the grid is a Cartesian product:

    sum_j phi~_j(x) = prod_d sum_k exp(-(x_d - c_{d,k})^2 / (2 B_d)).

The normalised feature vector is therefore the outer product of one small normalised
vector per dimension. Only a few centres per dimension carry weight at any state, so the
learner uses the `active` centres nearest to x in each dimension: prod_d active_d
features (25 of 900, 625 of 810,000 for 5 per dimension).

A hard window of the nearest centres is discontinuous: where the window moves (midway
between centres, which is where alpha = 0 lies on the thesis's 30-centre grid) the
feature it drops still has a few per cent of the largest's value, and the policy jumps.
So by default (`taper`) each 1-D Gaussian is lowered by its value at the window's
radius R = active / 2 spacings and cut at zero there,

    g(x - c) = max(exp(-(x - c)^2 / (2 B)) - exp(-R^2 / (2 B)), 0),

and x is held inside the grid's range. Every centre within R of x is in the window, the
ones outside have g = 0, so the window's features are the whole normalised vector and
they are continuous in x. They differ from Eq. 2.1.20's by at most the lowered mass
(a few per cent for the thesis's widths; `RbfGrid.dense_gaussian` is that reference).
With `taper=False` the features are Eq. 2.1.20's values exactly at the window's centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from segctl.compiled import inlined_kernel, kernel

_NORMALISER_REACH = 12.0
"""Centres further than this many standard deviations add nothing to the normaliser in float64."""


class GridRecord(NamedTuple):
    """An `RbfGrid` packed for the compiled kernels."""

    lows: np.ndarray
    spacings: np.ndarray
    counts: np.ndarray
    variances: np.ndarray
    active: np.ndarray
    strides: np.ndarray
    taper: bool


@dataclass(frozen=True)
class RbfGrid:
    """A grid of `counts[d]` centres over [lows[d], highs[d]] with variances `widths[d]` (B's diagonal)."""

    lows: np.ndarray
    highs: np.ndarray
    counts: np.ndarray
    widths: np.ndarray
    active: np.ndarray
    taper: bool = True

    @classmethod
    def build(
        cls, lows: list[float], highs: list[float], counts: list[int], widths: list[float], active: list[int],
        taper: bool = True,
    ) -> "RbfGrid":
        counts_arr = np.asarray(counts, dtype=np.int64)
        return cls(
            np.asarray(lows, dtype=np.float64),
            np.asarray(highs, dtype=np.float64),
            counts_arr,
            np.asarray(widths, dtype=np.float64),
            np.minimum(np.asarray(active, dtype=np.int64), counts_arr),
            bool(taper),
        )

    def check(self) -> None:
        """ValueError unless the geometry is one the compiled kernels can index safely: every array one
        entry per dimension, finite, highs above lows, positive widths, 1 <= active <= counts. A grid read
        from a file passes here before any kernel sees it (the kernels do no bounds checks)."""
        dims = len(self.counts)
        for name in ("lows", "highs", "widths", "active"):
            values = getattr(self, name)
            if values.ndim != 1 or values.shape[0] != dims:
                raise ValueError(f"the feature {name} have shape {values.shape}, not ({dims},) for a {dims}-D grid")
            if not np.issubdtype(values.dtype, np.number) or not np.isfinite(values).all():
                raise ValueError(f"the feature {name} are not finite numbers")
        if not (self.highs > self.lows).all():
            raise ValueError(f"the feature ranges are empty: highs {self.highs.tolist()} not above lows {self.lows.tolist()}")
        if not (self.widths > 0).all():
            raise ValueError(f"the feature widths {self.widths.tolist()} are not all positive")
        if not ((self.active >= 1) & (self.active <= self.counts) & (self.active <= 64)).all():
            raise ValueError(f"the active centres {self.active.tolist()} are not within 1..counts {self.counts.tolist()}"
                             " (and at most 64)")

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

    def record(self) -> "GridRecord":
        """The grid as the compiled kernels take it."""
        return GridRecord(self.lows, self.spacings, self.counts, self.widths, self.active, self.strides, self.taper)

    def sparse(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices, values) of the active normalised features at one observation."""
        indices = np.empty(self.max_active, dtype=np.int64)
        values = np.empty(self.max_active)
        scratch = np.empty((self.dimensions, int(self.active.max())))
        n = active_features(np.asarray(observation, dtype=np.float64), self.record(), indices, values, scratch)
        return indices[:n], values[:n]

    def dense(self, observation: np.ndarray) -> np.ndarray:
        """The full feature vector the kernel's sparse one is part of, over every centre (tests, small grids).

        Without the taper it is Eq. 2.1.20 and 2.1.21 (`dense_gaussian`); with it, each Gaussian
        lowered and cut at the window's radius, x held in the grid, then normalised the same way.
        """
        if not self.taper:
            return self.dense_gaussian(observation)
        x = np.clip(np.asarray(observation, dtype=np.float64), self.lows, self.lows + (self.counts - 1) * self.spacings)
        mesh = np.meshgrid(*(self.centres(d) for d in range(self.dimensions)), indexing="ij")
        unnormalised = np.ones(self.size)
        for d in range(self.dimensions):
            radius = 0.5 * self.active[d] * self.spacings[d]
            exponent = -((x[d] - mesh[d].ravel()) ** 2) / (2.0 * self.widths[d])
            unnormalised *= np.maximum(np.exp(exponent) - np.exp(-(radius**2) / (2.0 * self.widths[d])), 0.0)
        return unnormalised / unnormalised.sum()

    def dense_gaussian(self, observation: np.ndarray) -> np.ndarray:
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


@inlined_kernel
def dimension_factors(x: float, grid: GridRecord, d: int, out: np.ndarray) -> int:
    """Normalised 1-D Gaussians of dimension d's `active` centres nearest x, into out[d]; returns the
    first centre's index.

    out[d, j] = exp(-(x - c_{s+j})^2 / (2 B)) / sum_k exp(-(x - c_k)^2 / (2 B)), the factor of
    dimension d in Eq. 2.1.20 and 2.1.21. Exponents are shifted by the largest, so states far
    outside the grid still give finite, normalised values.
    """
    low, spacing, count = grid.lows[d], grid.spacings[d], grid.counts[d]
    variance, active = grid.variances[d], grid.active[d]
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
        out[d, j] = math.exp(-((x - centre) ** 2) / (2.0 * variance) - peak) / total
    return start


@inlined_kernel
def tapered_dimension_factors(x: float, grid: GridRecord, d: int, out: np.ndarray) -> int:
    """The tapered, normalised 1-D factors of dimension d's window around x, into out[d]; returns the
    first centre's index.

    g_j = max(exp(-(x - c_j)^2 / (2 B)) - exp(-R^2 / (2 B)), 0) with R = active / 2 spacings and x
    held in [c_0, c_last]; the window starts at the first centre closer than R, so it holds
    every non-zero g and its normalised values are the whole feature vector of this dimension.
    Both exponentials are shifted by the nearest centre's exponent, so narrow widths cannot
    underflow to 0 / 0.
    """
    low, spacing, count = grid.lows[d], grid.spacings[d], grid.counts[d]
    variance, active = grid.variances[d], grid.active[d]
    held = min(max(x, low), low + (count - 1) * spacing)
    position = (held - low) / spacing
    start = min(max(int(math.floor(position - 0.5 * active)) + 1, 0), count - active)
    nearest = min(max(int(math.floor(position + 0.5)), 0), count - 1)
    peak = -((held - (low + nearest * spacing)) ** 2) / (2.0 * variance)
    radius = 0.5 * active * spacing
    floor = math.exp(-(radius * radius) / (2.0 * variance) - peak)
    total = 0.0
    for j in range(active):
        centre = low + (start + j) * spacing
        value = max(math.exp(-((held - centre) ** 2) / (2.0 * variance) - peak) - floor, 0.0)
        out[d, j] = value
        total += value
    if total <= 0.0:  # only with one active centre, exactly midway: the nearer centre alone
        out[d, min(max(nearest - start, 0), active - 1)] = 1.0
        return start
    for j in range(active):
        out[d, j] /= total
    return start


@inlined_kernel
def window_factors(x: float, grid: GridRecord, d: int, out: np.ndarray) -> int:
    """Dimension d's normalised factors of the window around x (tapered or Eq. 2.1.20's) into out[d];
    its first centre. A row, not a view of it: a view in a compiled loop costs two atomic reference
    counts and keeps numba from dropping the arguments' (segctl/compiled.py)."""
    if grid.taper:
        return tapered_dimension_factors(x, grid, d, out)
    return dimension_factors(x, grid, d, out)


@kernel
def window_sizes(grid: GridRecord) -> tuple[int, int]:
    """(features in a window, widest dimension of it): prod_d active_d and max_d active_d."""
    max_active = 1
    widest = 0
    for d in range(grid.active.shape[0]):
        max_active *= grid.active[d]
        widest = max(widest, grid.active[d])
    return max_active, widest


@kernel
def advance(counter: np.ndarray, active: np.ndarray) -> None:
    """The next window position of a mixed-radix counter over the active centres, last dimension fastest."""
    d = counter.shape[0] - 1
    while d >= 0:
        counter[d] += 1
        if counter[d] < active[d]:
            return
        counter[d] = 0
        d -= 1


@kernel
def active_features(x: np.ndarray, grid: GridRecord, indices: np.ndarray, values: np.ndarray, scratch: np.ndarray) -> int:
    """Flat indices and values of the active features at x (their outer product); returns how many."""
    return separable_features(x, grid, indices, values, scratch, np.empty(x.shape[0], dtype=np.int64))


@kernel
def separable_features(
    x: np.ndarray, grid: GridRecord, indices: np.ndarray, values: np.ndarray, factors: np.ndarray, starts: np.ndarray,
    first: int = 0,
) -> int:
    """`active_features`, keeping the separable form too: each dimension's window `starts[d]` and
    normalised `factors[d]`, whose outer product the flat (indices, values) are, written from entry
    `first` on (a model's psi puts them after its other features; an offset, not a view)."""
    dims = x.shape[0]
    active = grid.active
    strides = grid.strides
    for d in range(dims):
        starts[d] = window_factors(x[d], grid, d, factors)
    # The outer product, one dimension at a time (the last fastest), in place from the back: entry
    # m of the first d dimensions becomes entries m * active[d] + a. Each value is the same product
    # (1 f_0) f_1 ... f_{d} in the same order as a counter over every dimension would give.
    total = 1
    indices[first] = 0
    values[first] = 1.0
    for d in range(dims):
        width = active[d]
        offset = starts[d] * strides[d]
        for m in range(total - 1, -1, -1):
            base_index = indices[first + m]
            base_value = values[first + m]
            for a in range(width - 1, -1, -1):
                indices[first + m * width + a] = base_index + (offset + a * strides[d])
                values[first + m * width + a] = base_value * factors[d, a]
        total *= width
    return total


@kernel
def linear_value(weights: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int) -> float:
    """theta' phi(x) over the active features (Eq. 2.1.18 and 2.1.19)."""
    total = 0.0
    for j in range(n):
        total += weights[indices[j]] * values[j]
    return total


@kernel
def dimension_slopes(x: float, grid: GridRecord, d: int, start: int, factors: np.ndarray, out: np.ndarray) -> None:
    """d f_j / d x of dimension d's normalised window factors `factors` (from the same x and `start`).

    f_j = g_j / S with S = sum_k g_k, so f_j' = g_j' / S - f_j S' / S = f_j (g_j' / g_j - S' / S);
    for a Gaussian g_j' / g_j = -(x - c_j) / B. With the taper, g_j = G_j - G(R) has
    g_j' = G_j' (zero where g_j = 0), S runs over the window, and x held at the grid's edge
    has slope 0; without it S runs over every centre (Eq. 2.1.20).
    """
    low, spacing, count = grid.lows[d], grid.spacings[d], grid.counts[d]
    variance, active, taper = grid.variances[d], grid.active[d], grid.taper
    last_centre = low + (count - 1) * spacing
    if taper and (x < low or x > last_centre):
        for j in range(active):
            out[j] = 0.0
        return
    if taper:
        radius = 0.5 * active * spacing
        # everything in units of the window's largest Gaussian, so narrow widths cannot overflow
        peak = -1e300
        for j in range(active):
            peak = max(peak, -((x - (low + (start + j) * spacing)) ** 2) / (2.0 * variance))
        floor = math.exp(-(radius * radius) / (2.0 * variance) - peak)
        total = 0.0
        weighted = 0.0
        for j in range(active):
            centre = low + (start + j) * spacing
            g = math.exp(-((x - centre) ** 2) / (2.0 * variance) - peak)
            out[j] = -(x - centre) / variance * g if g > floor else 0.0  # g_j', zero past the cut
            if g > floor:
                total += g - floor
                weighted += out[j]
        for j in range(active):
            out[j] = (out[j] - factors[j] * weighted) / total if total > 0.0 else 0.0
        return
    position = (x - low) / spacing
    nearest = min(max(int(math.floor(position + 0.5)), 0), count - 1)
    reach = int(_NORMALISER_REACH * math.sqrt(variance) / spacing) + 1
    peak = -((x - (low + nearest * spacing)) ** 2) / (2.0 * variance)
    total = 0.0
    weighted = 0.0
    for k in range(max(nearest - reach, 0), min(nearest + reach, count - 1) + 1):
        centre = low + k * spacing
        g = math.exp(-((x - centre) ** 2) / (2.0 * variance) - peak)
        total += g
        weighted += -(x - centre) / variance * g
    for j in range(active):
        centre = low + (start + j) * spacing
        out[j] = factors[j] * (-(x - centre) / variance - weighted / total)


@kernel
def value_gradient(
    weights: np.ndarray, x: np.ndarray, grid: GridRecord, gradient: np.ndarray, scratch: np.ndarray,
    starts: np.ndarray,
) -> float:
    """V(x) = theta' phi(x) and dV/dx (into `gradient`), from the separable factors and their slopes.

    d/dx_d prod_e f_e = f_d' prod_{e != d} f_e, summed over the active features with their weights.
    `scratch` is (2 * dims, widest): factors in the first dims rows, slopes in the rest; `starts`
    receives each dimension's window start.
    """
    dims = x.shape[0]
    active = grid.active
    for d in range(dims):
        starts[d] = window_factors(x[d], grid, d, scratch)
        dimension_slopes(x[d], grid, d, starts[d], scratch[d], scratch[dims + d])
        gradient[d] = 0.0
    total, _ = window_sizes(grid)
    counter = np.zeros(dims, dtype=np.int64)
    value = 0.0
    for _ in range(total):
        index = 0
        for d in range(dims):
            index += (starts[d] + counter[d]) * grid.strides[d]
        weight = weights[index]
        product = weight
        for d in range(dims):
            product *= scratch[d, counter[d]]
        value += product
        if weight != 0.0:
            for d in range(dims):
                term = weight * scratch[dims + d, counter[d]]
                for e in range(dims):
                    if e != d:
                        term *= scratch[e, counter[e]]
                gradient[d] += term
        advance(counter, active)
    return value
