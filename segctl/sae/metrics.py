"""Reconstruction figures of an auto-encoder, PCA-3 as the baseline, and what the code keeps.

Mean squared errors are in standardised units (z-scores with the training data's mean and
standard deviation), so the thesis's raw-input model, segctl's models and PCA compare on
one scale. Per variable: RMS error in physical units and R^2.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations_with_replacement
from typing import Any

import numpy as np

from segctl.segway.parameters import STATE_NAMES


@dataclass(frozen=True)
class Standardiser:
    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, states: np.ndarray) -> "Standardiser":
        return cls(states.mean(axis=0), np.maximum(states.std(axis=0), 1e-12))

    def __call__(self, states: np.ndarray) -> np.ndarray:
        return (states - self.mean) / self.scale


def reconstruction_figures(states: np.ndarray, reconstruction: np.ndarray, standardiser: Standardiser) -> dict[str, Any]:
    error = standardiser(reconstruction) - standardiser(states)
    per_variable = {}
    for j, name in enumerate(STATE_NAMES):
        residual = reconstruction[:, j] - states[:, j]
        variance = np.var(states[:, j])
        per_variable[name] = {
            "rms": float(np.sqrt(np.mean(residual**2))),
            "r2": float(1.0 - np.mean(residual**2) / variance) if variance > 0 else None,
        }
    return {"mse": float(np.mean(error**2)), "per_variable": per_variable}


@dataclass(frozen=True)
class Pca:
    """PCA with k components on standardised data (the linear baseline)."""

    standardiser: Standardiser
    components: np.ndarray  # (k, 4)

    @classmethod
    def fit(cls, states: np.ndarray, components: int = 3) -> "Pca":
        standardiser = Standardiser.fit(states)
        _, _, vt = np.linalg.svd(standardiser(states), full_matrices=False)
        return cls(standardiser, vt[:components])

    def reconstruct(self, states: np.ndarray) -> np.ndarray:
        z = self.standardiser(states)
        return (z @ self.components.T @ self.components) * self.standardiser.scale + self.standardiser.mean


def code_ranges(codes: np.ndarray) -> list[dict[str, float]]:
    """Per code dimension: min, max, 1st and 99th percentiles (for placing RBFs)."""
    return [
        {
            "min": float(codes[:, j].min()),
            "max": float(codes[:, j].max()),
            "p01": float(np.percentile(codes[:, j], 1)),
            "p99": float(np.percentile(codes[:, j], 99)),
        }
        for j in range(codes.shape[1])
    ]


def polynomial_features(codes: np.ndarray, degree: int) -> np.ndarray:
    columns = [np.ones(len(codes))]
    for d in range(1, degree + 1):
        for combo in combinations_with_replacement(range(codes.shape[1]), d):
            columns.append(np.prod(codes[:, combo], axis=1))
    return np.column_stack(columns)


def probe_r2(train_codes: np.ndarray, train_states: np.ndarray, codes: np.ndarray, states: np.ndarray,
             degree: int = 3) -> dict[str, float]:
    """How well each physical variable can be recovered from the code alone.

    A polynomial least-squares probe of `degree` is fitted on the training codes and
    scored (R^2) on `codes`: a variable the code has lost scores near zero, whatever the
    decoder does.
    """
    standardise = Standardiser.fit(train_codes)
    design_train = polynomial_features(standardise(train_codes), degree)
    design = polynomial_features(standardise(codes), degree)
    coefficients, *_ = np.linalg.lstsq(design_train, train_states, rcond=None)
    prediction = design @ coefficients
    scores = {}
    for j, name in enumerate(STATE_NAMES):
        variance = np.var(states[:, j])
        residual = np.mean((prediction[:, j] - states[:, j]) ** 2)
        scores[name] = float(1.0 - residual / variance) if variance > 0 else 0.0
    return scores


def reconstruction_summary(model: Any, pca: Pca, states: np.ndarray, standardiser: Standardiser, prefix: str) -> dict[str, Any]:
    """The code's reconstruction error on `states`, overall and per variable, beside PCA-3's (summary keys `prefix`_...)."""
    ours = reconstruction_figures(states, model.reconstruct(states), standardiser)
    baseline = reconstruction_figures(states, pca.reconstruct(states), standardiser)
    return {
        f"{prefix}_mse": ours["mse"],
        f"{prefix}_per_variable": ours["per_variable"],
        f"pca3_{prefix}_mse": baseline["mse"],
        f"pca3_{prefix}_per_variable": baseline["per_variable"],
    }


