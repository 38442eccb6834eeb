"""The collected-data file (data.h5): one dataset per quantity, units and names as attributes.

    time (N,)  state (N, 4)  state_estimate (N, 4)  input (N,)  reference (N,)  episode (N,)

The resolved collect config is stored as JSON in the file attribute `config`.
Reading validates what a learner relies on, so a bad file fails with a clear message.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from segctl.errors import InputError
from segctl.files import check_file, write_h5_atomic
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
    """Write data.h5 in one atomic write (built in memory: HDF5 does not survive a failed write)."""

    def fill(handle: h5py.File) -> None:
        handle.attrs["format"] = DATA_FORMAT
        handle.attrs["config"] = json.dumps(config)
        for name in ("time", "state", "state_estimate", "input", "reference", "episode"):
            dataset = handle.create_dataset(name, data=getattr(data, name))
            if name in ("state", "state_estimate"):
                dataset.attrs["columns"] = list(STATE_NAMES)
                dataset.attrs["units"] = list(STATE_UNITS)
            else:
                dataset.attrs["units"] = _UNITS[name]

    write_h5_atomic(path, fill)


MAX_ABS_VALUE = 1e6
"""No segway state comes near this (rad, rad/s); beyond it a file holds garbage, and squares overflow."""


def read_states(path: Path, max_bytes: float = float("inf")) -> np.ndarray:
    """The `state` dataset (N x 4, finite) of a data file, or an InputError saying what is wrong."""
    return read_data(path, max_bytes).state


def _dataset(handle: h5py.File, name: str, path: Path, rows: int | None, max_bytes: float) -> np.ndarray:
    """One real-valued dataset, checked for kind, type, size and (with `rows`) length before it is read."""
    item = handle[name]
    if not isinstance(item, h5py.Dataset):
        raise InputError(f"{path}: {name!r} is a {type(item).__name__.lower()}, not a dataset")
    kind = item.dtype.kind
    if kind not in "fiub":
        what = {"c": "complex", "V": "compound or opaque", "S": "text", "O": "object", "U": "text"}.get(kind, kind)
        raise InputError(f"{path}: {name!r} holds {what} values ({item.dtype}); real numbers are needed")
    declared = float(np.prod(item.shape, dtype=np.float64)) * max(item.dtype.itemsize, 8)
    if declared > max_bytes:
        raise InputError(f"{path}: {name!r} declares {declared / 1e9:.3g} GB ({item.shape}); the memory budget "
                         f"is {max_bytes / 1e9:.3g} GB (--memory-budget)")
    if rows is not None and (len(item.shape) == 0 or item.shape[0] != rows):
        raise InputError(f"{path}: {name!r} has shape {item.shape}; 'state' has {rows} rows")
    return np.asarray(item[()], dtype=np.float64)


def read_data(path: Path, max_bytes: float = float("inf")) -> CollectedData:
    """Read and validate a data.h5 file, refusing datasets that do not fit in `max_bytes`."""
    check_file(path, "data file")
    try:
        with h5py.File(path, "r") as handle:
            missing = [n for n in ("time", "state") if n not in handle]
            if missing:
                raise InputError(f"{path} has no {' or '.join(repr(m) for m in missing)} dataset")
            state = _dataset(handle, "state", path, None, max_bytes)
            if state.ndim != 2 or state.shape[1] != len(STATE_NAMES):
                raise InputError(f"{path}: 'state' must have {len(STATE_NAMES)} columns ({', '.join(STATE_NAMES)}), "
                                 f"has shape {state.shape}")
            n = state.shape[0]

            def optional(name: str, default: np.ndarray) -> np.ndarray:
                return _dataset(handle, name, path, n, max_bytes) if name in handle else default

            time = _dataset(handle, "time", path, None, max_bytes)
            estimate = optional("state_estimate", state)
            inputs = optional("input", np.zeros(n))
            reference = optional("reference", np.zeros(n))
            episode = optional("episode", np.zeros(n)).astype(np.int64)
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as error:
        raise InputError(f"{path} is not a readable HDF5 data file: {str(error)[:200]}") from None
    if state.shape[0] < 2:
        raise InputError(f"{path}: 'state' holds {state.shape[0]} rows; at least 2 are needed")
    if not np.all(np.isfinite(state)):
        bad = int(np.count_nonzero(~np.isfinite(state).all(axis=1)))
        raise InputError(f"{path}: 'state' holds non-finite values (NaN or inf) in {bad} rows")
    if np.abs(state).max() > MAX_ABS_VALUE:
        raise InputError(f"{path}: 'state' holds values up to {np.abs(state).max():.3g}; no segway state exceeds "
                         f"{MAX_ABS_VALUE:g} (rad, rad/s)")
    if time.shape != (state.shape[0],):
        raise InputError(f"{path}: 'time' has shape {time.shape}, expected ({state.shape[0]},)")
    if not np.all(np.isfinite(time)):
        raise InputError(f"{path}: 'time' holds non-finite values")
    return CollectedData(time, state, estimate, inputs, reference, episode)


def training_states(path: Path, max_samples: int | None = None, max_bytes: float = float("inf")) -> np.ndarray:
    """The states of a data file, alpha wrapped, at most `max_samples` of them (evenly spaced)."""
    states = with_wrapped_link_angle(read_states(path, max_bytes))
    if max_samples is not None and len(states) > max_samples:
        states = states[np.linspace(0, len(states) - 1, max_samples).astype(int)]
    return states
