"""The segway as real hardware has it: sensors, an input path and parameters that are not the model's.

The ideal plant of segway-model.md is the default (`PlantConfig()`), and with it nothing here runs:
every figure of the ideal plant stays bit for bit. A `[plant]` section adds, each drawn from the
run's seed:

- what is measured (`measure_into`, every sample): each angle quantised by its encoder (counts per
  revolution; the count is the floor, as an incremental encoder reports it); each rate either from
  its sensor (a gyro on the link: the true rate plus a bias drawn per episode) or by the backward
  difference of its quantised angle over one sample; then Gaussian noise of `noise_std` on each of
  the four signals. The controller and its reward see only this; evaluation scores the true state.
- how the input reaches the motor (`applied_input`): held back `input_delay` seconds (rounded to
  samples; the motor is at rest before the first command), saturated to +-u_max, then a dead zone
  of `dead_zone` volts on the motor voltage (V - sign(V) * dead_zone outside the band, 0 inside:
  the motor's breakaway voltage).
- which segway it is (`draw_parameters`): each parameter of `spread_parameters` drawn uniformly
  within +-`parameter_spread` of its Table 3.1 value, once per episode.

One episode's draws are a `PlantDraw`; `draw_plant` makes it from a seeded generator, so the same
config and seed give the same plants.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, NamedTuple

import numpy as np
from pydantic import Field, field_validator

from segctl.compiled import kernel
from segctl.schema import StrictModel
from segctl.segway.parameters import PARAMETER_ORDER, SegwayParameters

NonNegative = Annotated[float, Field(ge=0)]
FIXED_PARAMETERS = ("gravity", "max_input")
"""Not spread by default: gravity is known, and u_max is the controller's own limit, not the plant's."""
SPREAD_BY_DEFAULT = tuple(name for name in PARAMETER_ORDER if name not in FIXED_PARAMETERS)
RATE_SOURCES = ("sensor", "difference")


class PlantConfig(StrictModel):
    """The imperfections of a real segway; every default is the ideal plant."""

    noise_std: list[NonNegative] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0], min_length=4, max_length=4,
        description="Gaussian noise on each measured signal (alpha, beta, alpha_dot, beta_dot), rad and rad/s")
    gyro_bias: NonNegative = Field(
        0.0, le=10.0, description="bound of the rate sensors' bias, drawn uniformly per episode (rad/s)")
    encoder_counts: list[Annotated[int, Field(ge=0, le=100_000_000)]] = Field(
        default_factory=lambda: [0, 0], min_length=2, max_length=2,
        description="counts per revolution of the encoders on alpha and beta; 0: the angle is exact")
    rates: list[Literal["sensor", "difference"]] = Field(
        default_factory=lambda: ["sensor", "sensor"], min_length=2, max_length=2,
        description="how alpha_dot and beta_dot are measured: a rate sensor, or the difference of the angle")
    input_delay: Annotated[float, Field(ge=0, le=10.0)] = Field(
        0.0, description="seconds between a command and the motor (rounded to samples)")
    dead_zone: Annotated[float, Field(ge=0, le=1000.0)] = Field(
        0.0, description="volts of motor voltage that do not move the motor")
    parameter_spread: Annotated[float, Field(ge=0, lt=1)] = Field(
        0.0, description="each of spread_parameters drawn within +-this fraction of its value, per episode")
    spread_parameters: list[str] = Field(
        default_factory=lambda: list(SPREAD_BY_DEFAULT), max_length=len(PARAMETER_ORDER),
        description="the parameters parameter_spread draws")

    @field_validator("spread_parameters")
    @classmethod
    def _known_parameters(cls, names: list[str]) -> list[str]:
        unknown = [name for name in names if name not in PARAMETER_ORDER]
        if unknown:
            raise ValueError(f"unknown parameters {unknown}; choose from {list(PARAMETER_ORDER)}")
        if len(set(names)) != len(names):
            raise ValueError(f"parameters repeat: {names}")
        return names

    @property
    def ideal(self) -> bool:
        return self == PlantConfig()

    def senses_exactly(self) -> bool:
        """No noise, bias or quantisation, and every rate from its sensor: what is seen is the state."""
        return (not any(self.noise_std) and self.gyro_bias == 0 and not any(self.encoder_counts)
                and self.rates == ["sensor", "sensor"])

    def delay_samples(self, sample_time: float) -> int:
        return int(round(self.input_delay / sample_time))



class PlantDraw(NamedTuple):
    """One episode's plant, in the form the compiled kernels take."""

    segway: np.ndarray  # the drawn parameters, SegwayParameters.as_array() order
    noise: np.ndarray  # (steps + 1, 4) measurement noise of each sample; (0, 4) when nothing is sensed inexactly
    bias: np.ndarray  # (4,) added to sensor-measured rates (alpha_dot, beta_dot); zero elsewhere
    quantum: np.ndarray  # (2,) radians per count of alpha's and beta's encoders; 0 for an exact angle
    difference: np.ndarray  # (2,) bool: alpha_dot, beta_dot by the difference of the quantised angle
    delay: int  # samples between command and motor
    dead_band: float  # the dead zone in input units (|u| below it moves nothing)
    sensing: bool  # anything measured inexactly (else the kernels read the state itself)


def draw_parameters(base: SegwayParameters, plant: PlantConfig, rng: np.random.Generator) -> np.ndarray:
    """The episode's parameters: each of `spread_parameters` times U(1 - spread, 1 + spread)."""
    values = base.as_array()
    if plant.parameter_spread > 0:
        factors = rng.uniform(1.0 - plant.parameter_spread, 1.0 + plant.parameter_spread, len(PARAMETER_ORDER))
        for name in plant.spread_parameters:
            index = PARAMETER_ORDER.index(name)
            values[index] *= factors[index]
    return values


def draw_plant(base: SegwayParameters, plant: PlantConfig, sample_time: float, steps: int,
               rng: np.random.Generator) -> PlantDraw:
    """One episode's plant: its parameters, then its sensors' bias and noise, from `rng` in that order."""
    segway = draw_parameters(base, plant, rng)
    sensing = not plant.senses_exactly()
    bias = np.zeros(4)
    difference = np.array([source == "difference" for source in plant.rates], dtype=np.bool_)
    if plant.gyro_bias > 0:
        drawn = rng.uniform(-plant.gyro_bias, plant.gyro_bias, 2)
        bias[2:] = np.where(difference, 0.0, drawn)
    noisy = any(plant.noise_std)
    noise = rng.standard_normal((steps + 1, 4)) * np.asarray(plant.noise_std) if noisy else np.zeros((0, 4))
    quantum = np.array([2.0 * math.pi / c if c else 0.0 for c in plant.encoder_counts])
    u_max, gain = segway[PARAMETER_ORDER.index("max_input")], segway[PARAMETER_ORDER.index("input_gain")]
    return PlantDraw(segway, noise, bias, quantum, difference, plant.delay_samples(sample_time),
                     plant.dead_zone * u_max / gain, sensing)


def sensor_variances(plant: PlantConfig, sample_time: float) -> np.ndarray:
    """Each measured state variable's error variance by the plant's specification (a datasheet's, not a draw's):
    the noise, an encoder's rounding (a rate by difference: two roundings over the sample time) and the gyros'
    bias, uniform in +-gyro_bias, on the link's rate. What a Kalman filter of the measurements is told."""
    quantum = np.array([2 * np.pi / counts if counts else 0.0 for counts in plant.encoder_counts])
    variances = np.asarray(plant.noise_std, dtype=np.float64) ** 2 + np.concatenate([quantum ** 2 / 12, np.zeros(2)])
    for axis, source in enumerate(plant.rates):
        if source == "difference":
            variances[2 + axis] += quantum[axis] ** 2 / 6 / sample_time ** 2
    variances[2] += plant.gyro_bias ** 2 / 3
    return variances


def ideal_draw(segway: np.ndarray) -> PlantDraw:
    """The ideal plant of the parameter array `segway` as a draw: the kernels then take exactly the ideal path."""
    return PlantDraw(np.asarray(segway, dtype=np.float64), np.zeros((0, 4)), np.zeros(4), np.zeros(2), np.zeros(2, dtype=np.bool_), 0,
                     0.0, False)


@kernel
def quantised(angle: float, quantum: float) -> float:
    """The angle an encoder with `quantum` radians per count reports: its whole counts (floor)."""
    return math.floor(angle / quantum) * quantum if quantum > 0.0 else angle


@kernel
def measure_into(state: np.ndarray, step: int, noise: np.ndarray, bias: np.ndarray, quantum: np.ndarray,
                 difference: np.ndarray, previous_angles: np.ndarray, sample_time: float, out: np.ndarray) -> None:
    """What the sensors report at sample `step` of the true `state`, into `out`; `previous_angles` holds
    the last quantised angles (for rates by difference) and is moved on. Step 0 starts the encoders:
    a rate by difference reads 0 there (the episode starts at rest)."""
    for axis in range(2):
        angle = quantised(state[axis], quantum[axis])
        out[axis] = angle
        if difference[axis]:
            out[2 + axis] = 0.0 if step == 0 else (angle - previous_angles[axis]) / sample_time
        else:
            out[2 + axis] = state[2 + axis] + bias[2 + axis]
        previous_angles[axis] = angle
    if noise.shape[0] > 0:
        for i in range(4):
            out[i] += noise[step, i]


@kernel
def dead_zone_input(u: float, dead_band: float, u_max: float) -> float:
    """The saturated input after the motor's dead zone: sign(u) * max(|u| - band, 0), in input units."""
    u = min(max(u, -u_max), u_max)
    if dead_band <= 0.0:
        return u
    if u > dead_band:
        return u - dead_band
    if u < -dead_band:
        return u + dead_band
    return 0.0


@kernel
def applied_input(u: float, step: int, delay_line: np.ndarray, dead_band: float, u_max: float) -> float:
    """The input the motor gets over sample `step` (0-based) when `u` is commanded: the command of
    len(delay_line) samples before (0 before the first), through the dead zone. Moves the delay line on."""
    delay = delay_line.shape[0]
    if delay > 0:
        slot = step % delay
        held = delay_line[slot]
        delay_line[slot] = u
        u = held
    return dead_zone_input(u, dead_band, u_max)
