"""Wheel-angle reference signals for the feedback controller (thesis Sections 4.1.2 and 4.2).

The thesis's training reference (its Figure 4.1) is not recoverable, so the default is a
smoothed sequence of wheel positions; sine, multisine and the chirp used for validation
are the others. Each generator maps sample times to wheel angles (rad).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from segctl.schema import StrictModel


class _Reference(StrictModel):
    """Base of the references: strict, finite, bounded (segctl.schema)."""


class StepsReference(_Reference):
    """Wheel positions `levels` (rad), each held `hold_time` s, joined by raised-cosine ramps."""

    kind: Literal["steps"] = "steps"
    levels: list[float] = Field(default_factory=lambda: [0.0, 4.0, -2.0, 6.0, 1.0], min_length=1, max_length=10_000)
    hold_time: float = Field(4.0, gt=0)
    transition_time: float = Field(1.5, ge=0)

    @model_validator(mode="after")
    def _ramp_fits(self) -> "StepsReference":
        if self.transition_time > self.hold_time:
            raise ValueError("transition_time must not exceed hold_time")
        return self

    def __call__(self, time: np.ndarray) -> np.ndarray:
        levels = np.asarray(self.levels, dtype=np.float64)
        index = np.floor(time / self.hold_time).astype(int)
        current = levels[index % len(levels)]
        previous = levels[(index - 1) % len(levels)]
        previous = np.where(index == 0, current, previous)
        into_hold = time - index * self.hold_time
        if self.transition_time == 0:
            return current
        blend = np.clip(into_hold / self.transition_time, 0.0, 1.0)
        smooth = 0.5 - 0.5 * np.cos(np.pi * blend)
        return previous + (current - previous) * smooth


class SineReference(_Reference):
    """amplitude * sin(2 pi frequency t)."""

    kind: Literal["sine"] = "sine"
    amplitude: float = 2.0
    frequency: float = Field(0.1, gt=0)

    def __call__(self, time: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(2 * np.pi * self.frequency * time)


class MultisineReference(_Reference):
    """Sum of sines with given amplitudes, frequencies (Hz) and phases (rad)."""

    kind: Literal["multisine"] = "multisine"
    amplitudes: list[float] = Field(default_factory=lambda: [2.0, 1.0, 0.5], min_length=1, max_length=1_000)
    frequencies: list[float] = Field(default_factory=lambda: [0.05, 0.13, 0.31], min_length=1)
    phases: list[float] | None = None

    @model_validator(mode="after")
    def _same_lengths(self) -> "MultisineReference":
        n = len(self.amplitudes)
        if len(self.frequencies) != n or (self.phases is not None and len(self.phases) != n):
            raise ValueError("amplitudes, frequencies and phases must have the same length")
        if any(f <= 0 for f in self.frequencies):
            raise ValueError("frequencies must be positive")
        return self

    def __call__(self, time: np.ndarray) -> np.ndarray:
        phases = self.phases or [0.0] * len(self.amplitudes)
        signal = np.zeros_like(time)
        for amplitude, frequency, phase in zip(self.amplitudes, self.frequencies, phases):
            signal += amplitude * np.sin(2 * np.pi * frequency * time + phase)
        return signal


class ChirpReference(_Reference):
    """Linear chirp from `start_frequency` to `end_frequency` over `sweep_time` (Section 4.2)."""

    kind: Literal["chirp"] = "chirp"
    amplitude: float = 2.0
    start_frequency: float = Field(0.02, gt=0)
    end_frequency: float = Field(0.3, gt=0)
    sweep_time: float = Field(20.0, gt=0)

    def __call__(self, time: np.ndarray) -> np.ndarray:
        import scipy.signal  # heavy; only the chirp needs it

        # phi=-90 makes it a sine chirp, starting at zero like the other references
        return self.amplitude * scipy.signal.chirp(
            time, self.start_frequency, self.sweep_time, self.end_frequency, method="linear", phi=-90
        )


Reference = Annotated[
    StepsReference | SineReference | MultisineReference | ChirpReference, Field(discriminator="kind")
]


def reference_with_rate(reference: Reference, time: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference and its time derivative (for the wheel-velocity part of x_ref)."""
    values = reference(time)
    rate = np.gradient(values, time) if len(time) > 1 else np.zeros_like(values)
    return values, rate
