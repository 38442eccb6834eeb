"""The collected-data file (data.h5): one dataset per quantity, units and names as attributes.

    time (N,)  state (N, 4)  state_estimate (N, 4)  input (N,)  reference (N,)  episode (N,)

The resolved collect config is stored as JSON in the file attribute `config`.
Reading validates what a learner relies on, so a bad file fails with a clear message.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from segctl.errors import InputError
from segctl.segway.angles import with_wrapped_link_angle
from segctl.segway.parameters import STATE_NAMES, STATE_UNITS

DATA_FORMAT = 1


@dataclass
class CollectedData:
    """One row per sample; `state` columns are alpha, beta, alpha_dot, beta_dot."""

    time: np.ndarray
    state: np.ndarray
    state_estimate: np.ndarray
    input: np.ndarray
    reference: np.ndarray
    episode: np.ndarray


_UNITS = {
    "time": "s",
    "input": "1 (u in [-u_max, u_max]; V = N_s / u_max * u)",
    "reference": "rad (wheel angle)",
    "episode": "1",
}


def write_data(path: Path, data: CollectedData, config: dict[str, Any]) -> None:
    """Write data.h5 via a temp file, so a crash never leaves a half-written file."""
    tmp = path.with_name(f".{path.name}.tmp")
    # the whole file is built in memory and written once, so a full disk fails in one
    # plain write (HDF5 itself does not recover well from a failed write)
    handle = h5py.File(tmp, "w", driver="core", backing_store=False)
    try:
        handle.attrs["format"] = DATA_FORMAT
        handle.attrs["config"] = json.dumps(config)
        for name in ("time", "state", "state_estimate", "input", "reference", "episode"):
            dataset = handle.create_dataset(name, data=getattr(data, name))
            if name in ("state", "state_estimate"):
                dataset.attrs["columns"] = list(STATE_NAMES)
                dataset.attrs["units"] = list(STATE_UNITS)
            else:
                dataset.attrs["units"] = _UNITS[name]
        handle.flush()
        image = handle.id.get_file_image()
    finally:
        handle.close()
    try:
        with open(tmp, "wb") as out:
            out.write(image)
            out.flush()
            os.fsync(out.fileno())
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)


def read_states(path: Path) -> np.ndarray:
    """The `state` dataset (N x 4, finite) of a data file, or an InputError saying what is wrong."""
    return read_data(path).state


def read_data(path: Path) -> CollectedData:
    """Read and validate a data.h5 file."""
    if not path.is_file():
        raise InputError(f"data file not found: {path}")
    try:
        with h5py.File(path, "r") as handle:
            missing = [n for n in ("time", "state") if n not in handle]
            if missing:
                raise InputError(f"{path} has no {' or '.join(repr(m) for m in missing)} dataset")
            state = np.asarray(handle["state"][()], dtype=np.float64)
            n = state.shape[0] if state.ndim >= 1 else 0

            def optional(name: str, default: np.ndarray) -> np.ndarray:
                return np.asarray(handle[name][()]) if name in handle else default

            time = np.asarray(handle["time"][()], dtype=np.float64)
            estimate = optional("state_estimate", state)
            inputs = optional("input", np.zeros(n))
            reference = optional("reference", np.zeros(n))
            episode = optional("episode", np.zeros(n, dtype=np.int32))
    except InputError:
        raise
    except (OSError, KeyError, ValueError) as error:
        raise InputError(f"{path} is not a readable HDF5 data file: {error}") from None
    if state.ndim != 2 or state.shape[1] != len(STATE_NAMES):
        raise InputError(
            f"{path}: 'state' must have {len(STATE_NAMES)} columns ({', '.join(STATE_NAMES)}), has shape {state.shape}"
        )
    if state.shape[0] < 2:
        raise InputError(f"{path}: 'state' holds {state.shape[0]} rows; at least 2 are needed")
    if not np.all(np.isfinite(state)):
        bad = int(np.count_nonzero(~np.isfinite(state).all(axis=1)))
        raise InputError(f"{path}: 'state' holds non-finite values (NaN or inf) in {bad} rows")
    if time.shape != (state.shape[0],):
        raise InputError(f"{path}: 'time' has shape {time.shape}, expected ({state.shape[0]},)")
    return CollectedData(time, state, estimate, inputs, reference, episode)


def read_data_config(path: Path) -> dict[str, Any]:
    with h5py.File(path, "r") as handle:
        return json.loads(handle.attrs["config"])


def training_states(path: Path, max_samples: int | None = None) -> np.ndarray:
    """The states of a data file, alpha wrapped, at most `max_samples` of them (evenly spaced)."""
    states = with_wrapped_link_angle(read_states(path))
    if max_samples is not None and len(states) > max_samples:
        states = states[np.linspace(0, len(states) - 1, max_samples).astype(int)]
    return states
