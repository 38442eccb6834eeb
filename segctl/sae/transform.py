"""An input transform that keeps small motions visible to the auto-encoder's cost.

The learner's data swing the link through +-pi, while balancing lives within a few hundredths
of a radian: standardised, the chirp's alpha (+-0.02 rad) is about 1 % of the data's spread and
a plain squared error gives it up (issue 24). `input_transform = "asinh"` maps each variable as

    y = c asinh(x / c)        (inverse: x = c sinh(y / c))

before standardisation: linear for |x| << c (a small motion keeps its size), logarithmic for
|x| >> c (a full swing is compressed), so the reconstruction error is weighed relative to the
amplitude, per variable, with the scale c of `transform_scales`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from segctl.compiled import kernel

if TYPE_CHECKING:  # torch is imported by the auto-encoder, not by the learner's compiled encoder (1.5 s)
    import torch


def asinh_forward(x: torch.Tensor, scales: torch.Tensor) -> torch.Tensor:
    """y = c asinh(x / c), variable by variable (the last axis)."""
    return scales * x.div(scales).asinh()


def asinh_inverse(y: torch.Tensor, scales: torch.Tensor) -> torch.Tensor:
    """x = c sinh(y / c): the inverse of asinh_forward."""
    return scales * y.div(scales).sinh()


def asinh_forward_array(x: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """asinh_forward on numpy arrays (for fitting the standardisation)."""
    return scales * np.arcsinh(x / scales)


@kernel
def asinh_scalar(x: float, scale: float) -> float:
    """One variable of asinh_forward, inside the learner's compiled encoder."""
    return scale * math.asinh(x / scale)
