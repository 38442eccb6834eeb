"""A policy network from another library (e.g. Stable-Baselines3) as plain arrays.

So that `segctl evaluate` judges every method through the same rollout path, a peer's
deterministic actor is exported to `policy-mlp.npz`: its layers, hidden activation and
output transform, loaded with `allow_pickle=False` and evaluated in numpy (no torch,
no unpickling of the peer's own files).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from segctl.errors import InputError
from segctl.files import load_npz, write_npz_atomic
from segctl.segway.reward import observe, observed_indices

MLP_POLICY_FILE = "policy-mlp.npz"
_HIDDEN = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh, "identity": lambda x: x}
_OUTPUT = {"tanh": np.tanh, "clip": lambda x: np.clip(x, -1.0, 1.0)}


@dataclass
class MlpPolicy:
    """u = u_max * output(W_n act(... act(W_1 x + b_1)) + b_n) on the observed variables."""

    layers: list[tuple[np.ndarray, np.ndarray]]
    hidden_activation: str
    output_transform: str
    observed: tuple[str, ...]
    u_max: float
    metadata: dict[str, Any]

    def input(self, state: np.ndarray) -> float:
        x = np.empty(len(self.observed))
        observe(np.asarray(state, dtype=np.float64), observed_indices(self.observed), x)
        for i, (weight, bias) in enumerate(self.layers):
            x = weight @ x + bias
            if i < len(self.layers) - 1:
                x = _HIDDEN[self.hidden_activation](x)
        return float(self.u_max * _OUTPUT[self.output_transform](x)[0])


def save_mlp_policy(path: Path, policy: MlpPolicy) -> None:
    arrays: dict[str, np.ndarray] = {}
    for i, (weight, bias) in enumerate(policy.layers):
        arrays[f"weight_{i}"] = np.asarray(weight, dtype=np.float64)
        arrays[f"bias_{i}"] = np.asarray(bias, dtype=np.float64)
    description = {"hidden_activation": policy.hidden_activation, "output_transform": policy.output_transform,
                   "observed": list(policy.observed), "u_max": policy.u_max, "layers": len(policy.layers),
                   "metadata": policy.metadata}
    write_npz_atomic(path, {"description": np.array(json.dumps(description)), **arrays})


def load_mlp_policy(path: Path) -> MlpPolicy:
    data = load_npz(path, "MLP policy")
    try:
        description = json.loads(str(data["description"]))
        layers = [(data[f"weight_{i}"], data[f"bias_{i}"]) for i in range(int(description["layers"]))]
        known = description["hidden_activation"] in _HIDDEN and description["output_transform"] in _OUTPUT
    except (ValueError, TypeError, KeyError, json.JSONDecodeError, RecursionError) as error:
        raise InputError(f"{path} is not a plain-array MLP policy ({type(error).__name__}: {error})") from None
    if not known:
        raise InputError(f"{path}: unknown activation or output transform")
    return MlpPolicy(layers, description["hidden_activation"], description["output_transform"],
                     tuple(description["observed"]), float(description["u_max"]), description.get("metadata", {}))
