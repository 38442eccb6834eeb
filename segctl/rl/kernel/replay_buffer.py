"""The replay buffer's arrays (rl/kernel/replay.py stores and replays them)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ReplayBuffer(NamedTuple):
    observations: np.ndarray  # (capacity, dims)
    inputs: np.ndarray  # (capacity,)
    rewards: np.ndarray  # (capacity,)
    next_observations: np.ndarray  # (capacity, dims)
    counters: np.ndarray  # int64[2]: transitions held, next slot
