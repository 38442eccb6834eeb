"""Honest summaries of learning figures over seeds: median, IQM and a bootstrap confidence interval.

The convention of rliable (Agarwal et al., "Deep RL at the edge of the statistical precipice",
2021): the interquartile mean (the mean of the middle 50 %) is robust to a few outlying
seeds yet uses more of them than the median; its uncertainty is a percentile bootstrap
interval over seeds. scipy.stats does the bootstrap; every interval takes a seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def iqm(values: np.ndarray | list[float]) -> float:
    """Interquartile mean: the mean after dropping the lowest and highest 25 %."""
    from scipy import stats  # here, not at the top: scipy.stats costs a second of every command's start

    return float(stats.trim_mean(np.asarray(values, dtype=np.float64), 0.25))


def _iqm_statistic(sample: np.ndarray, axis: int = -1) -> np.ndarray:
    from scipy import stats

    return stats.trim_mean(sample, 0.25, axis=axis)


def bootstrap_interval(
    values: np.ndarray | list[float], statistic: str = "iqm", seed: int = 0, confidence: float = 0.95,
    resamples: int = 5000,
) -> tuple[float, float] | None:
    """A percentile bootstrap interval of the IQM (or median) over seeds; None for fewer than 2 values."""
    sample = np.asarray(values, dtype=np.float64)
    if sample.size < 2:
        return None
    if np.all(sample == sample[0]):  # no spread: the interval is the value itself
        return float(sample[0]), float(sample[0])
    from scipy import stats

    function = _iqm_statistic if statistic == "iqm" else np.median
    result = stats.bootstrap((sample,), function, confidence_level=confidence, n_resamples=resamples,
                             method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def describe(values: list[float], seed: int = 0) -> dict[str, Any]:
    """n, median, IQM and the 95 % bootstrap intervals of both."""
    sample = np.asarray(values, dtype=np.float64)
    if sample.size == 0:
        return {"n": 0, "median": None, "iqm": None, "iqm_ci95": None, "median_ci95": None}
    return {
        "n": int(sample.size),
        "median": float(np.median(sample)),
        "iqm": iqm(sample),
        "iqm_ci95": bootstrap_interval(sample, "iqm", seed),
        "median_ci95": bootstrap_interval(sample, "median", seed),
        "values": [float(v) for v in sample],
    }
