"""What a run will need in memory, estimated before it is claimed, against a budget.

A config can be valid and still not fit: 10^9 features, a day of data at 1 ms, a hidden
layer of 10^6 units over 10^6 samples. Each command lists its large arrays as
(setting, bytes) pairs; the largest total is refused with exit 2, naming the setting,
instead of failing with a MemoryError (or worse) after the run exists.

The budget is `--memory-budget GB`, else $SEGCTL_MEMORY_BUDGET (GB), else half of this
machine's memory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from segctl.errors import InputError

BUDGET_VARIABLE = "SEGCTL_MEMORY_BUDGET"
GB = 1e9


@dataclass(frozen=True)
class Need:
    """`bytes` of memory that grow with the config setting `setting` (what a user would change)."""

    setting: str
    bytes: float
    what: str


def machine_memory() -> float:
    """Physical memory in bytes."""
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def memory_budget(option: float | None = None) -> float:
    """The budget in bytes: the option, else the environment variable, else half the machine."""
    if option is None:
        text = os.environ.get(BUDGET_VARIABLE, "").strip()
        if text:
            try:
                option = float(text)
            except ValueError:
                raise InputError(f"${BUDGET_VARIABLE} must be a number of GB, got {text[:40]!r}") from None
    if option is None:
        return machine_memory() / 2
    if not 0 < option < 1e9:
        raise InputError(f"the memory budget must be a positive number of GB, got {option!r}")
    return option * GB


def check_memory(needs: list[Need], budget: float) -> None:
    """Refuse (InputError) when the needs add up to more than `budget` bytes, naming the largest."""
    total = sum(need.bytes for need in needs)
    if total <= budget:
        return
    largest = max(needs, key=lambda need: need.bytes)
    raise InputError(
        f"{largest.setting}: the run would need about {_size(total)} of memory ({largest.what}: "
        f"{_size(largest.bytes)}); the budget is {_size(budget)} (--memory-budget or ${BUDGET_VARIABLE})"
    )


def _size(count: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if count >= scale:
            return f"{count / scale:.3g} {unit}"
    return f"{count:.0f} B"


FLOAT = 8


def learner_needs(
    features: int, steps: int, trials: int, replay_capacity: int = 0, dims: int = 1,
    trace_window: int = 1, active_features: int = 1,
) -> list[Need]:
    """Actor and critic weights, their checkpoint copies and a trial's trajectory (Algorithm 1);
    the eligibility trace's window (indices and values of each kept step's active features, Eq. 2.1.12);
    the replay buffer with a checkpoint copy. A learner's own arrays are its table's `memory`."""
    needs = [
        Need("features.counts", 6.0 * features * FLOAT, f"{features:.3g} features x 6 weight arrays"),
        Need("trial.duration / trial.sample_time", 16.0 * steps * FLOAT, f"{steps:.3g} steps per trial"),
        Need("trials", 64.0 * trials, f"{trials:.3g} trial records"),
        Need("learning.trace_decay, learning.discount, learning.trace_tolerance",
             2.0 * trace_window * (active_features + dims * 8) * FLOAT,
             f"a trace window of {trace_window:.3g} steps x {active_features:.3g} active features"),
    ]
    if replay_capacity:
        needs.append(Need("replay.capacity", 3.0 * (2 * dims + 2) * replay_capacity * FLOAT,
                          f"{replay_capacity:.3g} transitions"))
    return needs


def collect_needs(samples: int) -> list[Need]:
    """time, state, estimate, input, reference, episode: 12 numbers a sample, three copies."""
    return [Need("duration / sample_time x episodes", 3.0 * 12 * samples * FLOAT, f"{samples:.3g} samples")]


def autoencoder_needs(layers: list[int], rows: int, chunk: int, float_bytes: int) -> list[Need]:
    """Weights with gradients and Adam moments, the data, and one chunk's activations and gradients."""
    parameters = sum(a * b + b for a, b in zip(layers[:-1], layers[1:])) * 2  # encoder and decoder
    widest = max(layers)
    return [
        Need("layers", 5.0 * parameters * float_bytes, f"{parameters:.3g} weights x 5 copies"),
        Need("max_samples (or the data's size)", 4.0 * rows * len(layers) * float_bytes + rows * 4 * FLOAT * 3,
             f"{rows:.3g} samples"),
        Need("chunk_size / batch_size", 3.0 * chunk * 2 * sum(layers) * float_bytes,
             f"{chunk:.3g} samples x {widest:.3g} units per chunk"),
    ]
