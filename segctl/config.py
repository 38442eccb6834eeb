"""Pydantic models of every command's config, and loading: TOML preset + `--set` overrides.

Every model forbids unknown keys, so a typo is an error that names the key, not a
silently ignored setting. Validation happens before any run directory is claimed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from segctl.errors import InputError
from segctl.segway.dynamics import DEFAULT_MAX_SUBSTEP
from segctl.segway.parameters import SegwayParameters
from segctl.segway.references import Reference, StepsReference

NonNegative = Annotated[float, Field(ge=0)]
Positive = Annotated[float, Field(gt=0)]


class StrictModel(BaseModel):
    """Base of all configs: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")


class ControllerConfig(StrictModel):
    """Observer-based discrete LQR of Section 4.1.2 (weights on [alpha, beta, alpha_dot, beta_dot])."""

    state_weights: list[NonNegative] = Field(default_factory=lambda: [100.0, 300.0, 1.0, 10.0], min_length=4, max_length=4)
    input_weight: Positive = 0.1
    process_noise: list[Positive] = Field(
        default_factory=lambda: [1e-6, 1e-6, 1e-2, 1e-2], min_length=4, max_length=4,
        description="observer design: process noise variances per state",
    )
    measurement_noise: list[Positive] = Field(
        default_factory=lambda: [1e-6, 1e-6], min_length=2, max_length=2,
        description="observer design: measurement noise variances of alpha, beta",
    )
    measurement_noise_std: list[NonNegative] = Field(
        default_factory=lambda: [0.0, 0.0], min_length=2, max_length=2,
        description="noise actually added to the measured alpha, beta (rad)",
    )
    excitation_std: NonNegative = Field(0.0, description="additive Gaussian input excitation, std of u")
    excitation_hold: Annotated[int, Field(ge=1)] = Field(
        50, description="samples each excitation value is held"
    )


class CollectConfig(StrictModel):
    """`segctl collect`: closed-loop data for the auto-encoder (Section 4.1.2)."""

    seed: int = 0
    duration: Positive = Field(20.0, description="seconds per episode")
    sample_time: Positive = Field(0.001, description="data and controller sampling time (s)")
    episodes: Annotated[int, Field(ge=1)] = 1
    initial_state: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0], min_length=4, max_length=4)
    initial_state_spread: list[NonNegative] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0], min_length=4, max_length=4,
        description="episodes start uniformly within initial_state +- spread (seeded)",
    )
    reference: Reference = Field(default_factory=StepsReference)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    segway: SegwayParameters = Field(default_factory=SegwayParameters)
    max_substep: Positive = Field(DEFAULT_MAX_SUBSTEP, description="largest RK4 sub-step (s)")

    @model_validator(mode="after")
    def _time_step_fits(self) -> "CollectConfig":
        if self.sample_time >= self.duration:
            raise ValueError(f"sample_time ({self.sample_time}) must be smaller than duration ({self.duration})")
        return self


ConfigT = TypeVar("ConfigT", bound=BaseModel)


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML preset as a dict; a missing or malformed file is an InputError."""
    if not path.is_file():
        raise InputError(f"config file not found: {path}")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"config file {path} is not valid TOML: {error}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """'a.b=value' -> (['a', 'b'], value); the value is read as TOML, else kept as a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise InputError(f"--set expects key=value, got {text!r}")
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Set each dotted key of `overrides` in a copy of `data`."""
    result = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = result
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise InputError(f"--set {'.'.join(path)}: '{part}' is a value, not a table")
            node = child
        node[path[-1]] = value
    return result


def _deep_copy(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in data.items()}


def format_validation_error(error: ValidationError) -> str:
    """One line per problem: 'key.path: what is wrong'."""
    lines = []
    for item in error.errors():
        location = ".".join(str(part) for part in item["loc"]) or "(config)"
        if item["type"] == "extra_forbidden":
            lines.append(f"{location}: unknown key")
        else:
            message = item["msg"].removeprefix("Value error, ")
            lines.append(f"{location}: {message} (got {item.get('input')!r})")
    return "\n".join(lines)


def validate_config(model: type[ConfigT], data: dict[str, Any]) -> ConfigT:
    """Validate a config dict, turning pydantic's errors into one InputError."""
    try:
        return model.model_validate(data)
    except ValidationError as error:
        raise InputError("invalid config:\n" + format_validation_error(error)) from None


def load_config(
    model: type[ConfigT],
    path: Path | None,
    overrides: list[str] | None = None,
    seed: int | None = None,
) -> ConfigT:
    """Preset (or the model's defaults) -> overrides -> `--seed` -> validated config."""
    data = read_toml(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    if seed is not None:
        data["seed"] = seed
    return validate_config(model, data)
