"""The hidden-layer activations an auto-encoder may use: one table for config, torch and numba.

The index of a name is its code in the compiled encoder (sae/encoder_kernel.py); the
torch module of each is looked up in sae/model.py. Importing this costs nothing (no torch).
"""

from __future__ import annotations

from typing import Literal

ACTIVATION_NAMES: tuple[str, ...] = ("identity", "sigmoid", "tanh", "relu", "elu")
Activation = Literal["identity", "sigmoid", "tanh", "relu", "elu"]
assert ACTIVATION_NAMES == Activation.__args__  # type: ignore[attr-defined]


def activation_code(name: str) -> int:
    """The compiled encoder's code of an activation (ValueError for an unknown name)."""
    if name not in ACTIVATION_NAMES:
        raise ValueError(f"unknown activation {name!r}; choose from {', '.join(ACTIVATION_NAMES)}")
    return ACTIVATION_NAMES.index(name)
