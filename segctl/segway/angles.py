"""Angle wrapping: the link angle is wrapped to [-pi, pi) wherever it is observed or rewarded."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """An angle (or array of angles) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def with_wrapped_link_angle(states: np.ndarray) -> np.ndarray:
    """A copy of full states (..., 4) with alpha wrapped."""
    out = np.array(states, dtype=np.float64, copy=True)
    out[..., 0] = wrap_angle(out[..., 0])
    return out
