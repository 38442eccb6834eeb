"""Pydantic models of every command's config, and loading: TOML preset + `--set` overrides.

Every model forbids unknown keys, so a typo is an error that names the key, not a
silently ignored setting. Validation happens before any run directory is claimed.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, Field, ValidationError, model_validator

from segctl.errors import InputError, shorten
from segctl.files import check_file
from segctl.rl.learners import learner_for, learner_names
from segctl.sae.activations import Activation
from segctl.schema import Seed, StrictModel
from segctl.segway.parameters import (
    DEFAULT_INTEGRATOR,
    DEFAULT_MAX_SUBSTEP,
    STATE_NAMES,
    SegwayParameters,
)
from segctl.segway.plant import PlantConfig
from segctl.segway.references import Reference, StepsReference

NonNegative = Annotated[float, Field(ge=0)]
Positive = Annotated[float, Field(gt=0)]


Count = Annotated[int, Field(ge=1, le=10_000_000)]
"""Iterations, trials, intervals: at least one, at most ten million."""
SampleTime = Annotated[float, Field(ge=1e-6, le=10.0)]
MAX_STEPS_PER_TRIAL = 1_000_000
MAX_SAMPLES_PER_EPISODE = 100_000_000
MAX_SUBSTEPS = 10_000
MAX_FEATURES = 1_000_000_000
"""Above this the feature count overflows nothing yet, but no machine holds the weights."""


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
    excitation_hold: Count = Field(
        50, description="samples each excitation value is held"
    )


class CollectConfig(StrictModel):
    """`segctl collect`: closed-loop data for the auto-encoder (Section 4.1.2)."""

    seed: Seed = 0
    duration: Annotated[float, Field(gt=0, le=1e5)] = Field(20.0, description="seconds per episode")
    sample_time: SampleTime = Field(0.001, description="data and controller sampling time (s)")
    episodes: Annotated[int, Field(ge=1, le=100_000)] = 1
    initial_state: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0], min_length=4, max_length=4)
    initial_state_spread: list[NonNegative] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0], min_length=4, max_length=4,
        description="episodes start uniformly within initial_state +- spread (seeded)",
    )
    falling_fraction: Annotated[float, Field(ge=0, le=1)] = Field(
        0.0, description="fraction of episodes run without the controller (excitation only): the link falls and swings"
    )
    reference: Reference = Field(default_factory=StepsReference)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    segway: SegwayParameters = Field(default_factory=SegwayParameters)
    plant: PlantConfig = Field(default_factory=PlantConfig, description="each episode's imperfections (segway/plant.py)")
    max_substep: Annotated[float, Field(ge=1e-7, le=1.0)] = Field(DEFAULT_MAX_SUBSTEP, description="largest RK4 sub-step (s)")
    integrator: Literal["dop853", "rk4"] = Field(
        "rk4", description="at 1 ms samples one RK4 step (4 evaluations) is already exact enough; 'dop853' takes 12"
    )

    @model_validator(mode="before")
    @classmethod
    def _steps_by_default(cls, data: Any) -> Any:
        """`--set reference.levels=...` on the default reference means the default kind, steps."""
        if isinstance(data, dict) and isinstance(data.get("reference"), dict) and "kind" not in data["reference"]:
            data = {**data, "reference": {"kind": "steps", **data["reference"]}}
        return data

    @model_validator(mode="after")
    def _time_step_fits(self) -> "CollectConfig":
        check_time_grid(self.duration, self.sample_time, self.max_substep, MAX_SAMPLES_PER_EPISODE, "duration")
        return self


def check_time_grid(duration: float, sample_time: float, max_substep: float, max_steps: int, name: str) -> None:
    """A trial or episode of `duration` at `sample_time`, each sample `max_substep`-integrated, must fit."""
    if sample_time >= duration:
        raise ValueError(f"sample_time ({sample_time}) must be smaller than {name} ({duration})")
    steps = duration / sample_time
    if steps > max_steps:
        raise ValueError(f"{name} / sample_time = {steps:.3g} samples; at most {max_steps:.3g} fit")
    if sample_time / max_substep > MAX_SUBSTEPS:
        raise ValueError(f"sample_time / max_substep = {sample_time / max_substep:.3g} sub-steps per sample; at most {MAX_SUBSTEPS}")


ConfigT = TypeVar("ConfigT", bound=BaseModel)


MAX_NESTING = 8
"""Config values nest (tables, arrays) at most this deep: deeper is never a segctl setting."""
MAX_CONFIG_BYTES = 1_000_000


def _depth(value: Any) -> int:
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 0


def _parse_toml(text: str, where: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"{where} is not valid TOML: {shorten(str(error), 200)}") from None
    except RecursionError:
        raise InputError(f"{where} nests more than {MAX_NESTING} levels deep") from None
    if _depth(data) > MAX_NESTING + 1:
        raise InputError(f"{where} nests more than {MAX_NESTING} levels deep")
    return data


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML preset as a dict; a missing, oversized or malformed file is an InputError."""
    check_file(path, "config file")
    try:
        raw = path.read_bytes()[: MAX_CONFIG_BYTES + 1]
    except OSError as error:
        raise InputError(f"cannot read config file {path}: {error.strerror}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise InputError(f"config file {path} is larger than {MAX_CONFIG_BYTES} bytes: not a segctl preset")
    try:
        text = raw.decode()
    except UnicodeDecodeError:
        raise InputError(f"config file {path} is not valid TOML: not UTF-8 text") from None
    return _parse_toml(text, f"config file {path}")


def parse_override(text: str) -> tuple[list[str], Any]:
    """'a.b=value' -> (['a', 'b'], value); the value is read as TOML, else kept as a string.

    A value is one line: a newline would let one `--set` smuggle in a second key.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    path = _key_path(key) if sep and key else None
    if path is None:
        raise InputError(f"--set expects key=value, got {shorten(text)}")
    if "\n" in text or "\r" in text:
        raise InputError(f"--set {shorten(key)}: the value must be on one line")
    if len(text) > MAX_CONFIG_BYTES:
        raise InputError(f"--set {shorten(key)}: the value is longer than {MAX_CONFIG_BYTES} characters")
    try:
        parsed = tomllib.loads(f"value = {raw}")
    except tomllib.TOMLDecodeError:
        return path, raw.strip()
    except RecursionError:
        raise InputError(f"--set {shorten(key)}: the value nests more than {MAX_NESTING} levels deep") from None
    if _depth(parsed["value"]) > MAX_NESTING:
        raise InputError(f"--set {shorten(key)}: the value nests more than {MAX_NESTING} levels deep")
    return path, parsed["value"]


def _key_path(key: str) -> list[str] | None:
    """A dotted TOML key as its parts: `a.b` -> [a, b]; `space."learning.rate"` -> [space, learning.rate]."""
    if "\n" in key or "\r" in key:
        return None
    try:
        table: Any = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        return None
    path = []
    while isinstance(table, dict):
        if len(table) != 1:
            return None
        (part, table), = table.items()
        path.append(part)
    return path if all(part.strip() for part in path) else None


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
            message = shorten(item["msg"].removeprefix("Value error, "), 300, quote=False)
            # a check of the whole config has the whole config as its input: nothing to quote
            got = f" (got {shorten(item.get('input'))})" if item["loc"] else ""
            lines.append(f"{location}: {message}{got}")
    return "\n".join(lines)


def validate_config(model: type[ConfigT], data: dict[str, Any]) -> ConfigT:
    """Validate a config dict, turning pydantic's errors into one InputError."""
    try:
        return model.model_validate(data)
    except ValidationError as error:
        raise InputError("invalid config:\n" + format_validation_error(error)) from None
    except RecursionError:
        raise InputError(f"invalid config: nests more than {MAX_NESTING} levels deep") from None


def plant_file_overrides(path: Path | None) -> list[str]:
    """`--plant FILE`: the [plant] table of a TOML file (configs/plant-*.toml) as `--set plant.key=value`
    overrides, to go before the user's own (InputError if the file has no [plant] table)."""
    if path is None:
        return []
    table = read_toml(path).get("plant")
    if not isinstance(table, dict):
        raise InputError(f"{path} has no [plant] table")
    return [f"plant.{key}={json.dumps(value)}" for key, value in table.items()]


def load_config(
    model: type[ConfigT],
    path: Path | str | None,
    overrides: list[str] | None = None,
    seed: int | None = None,
    preset: dict[str, Any] | None = None,
) -> ConfigT:
    """Preset file (or the `preset` dict, or the model's defaults) -> overrides -> `--seed` -> validated config."""
    data = read_toml(Path(path)) if path is not None else (preset or {})
    data = apply_overrides(data, overrides or [])
    if seed is not None:
        data["seed"] = seed
    return validate_config(model, data)


THESIS_START_STATE = [-0.39269908169872414, 0.0, 0.0, 0.0]  # [-pi/8, 0, 0, 0]


class FeatureConfig(StrictModel):
    """Normalised RBF grid (Eq. 2.1.17 to 2.1.21), one entry per observed (or code) dimension."""

    counts: list[Annotated[int, Field(ge=1, le=100_000)]] = Field(default_factory=lambda: [30, 30], min_length=1, max_length=8)
    ranges: list[Annotated[list[float], Field(min_length=2, max_length=2)]] | Literal["auto"] = Field(
        default_factory=lambda: [[-3.141592653589793, 3.141592653589793], [-25.0, 25.0]],
        description="[low, high] per dimension, or 'auto' from the encoder's stored code ranges",
    )
    widths: list[Positive] | Literal["auto"] = Field(
        default_factory=lambda: [0.035, 2.5],
        description="B's diagonal (variances), or 'auto': (width_overlap * spacing)^2",
    )
    active: Annotated[int, Field(ge=1, le=64)] = Field(5, description="centres used per dimension at each state")
    window: Literal["taper", "nearest"] = Field(
        "taper",
        description="'taper': each Gaussian lowered to zero at the window's edge, so features and policy are "
        "continuous; 'nearest': Eq. 2.1.20's values at the nearest centres (jumps where the window moves)",
    )
    width_overlap: Positive = Field(0.9, description="auto widths: std / grid spacing (thesis presets: 0.86-0.92)")
    auto_margin: NonNegative = Field(0.1, description="auto ranges: fraction of the 1-99 % range added each side")

    @model_validator(mode="after")
    def _consistent(self) -> "FeatureConfig":
        n = len(self.counts)
        if self.ranges != "auto":
            if len(self.ranges) != n:
                raise ValueError(f"ranges has {len(self.ranges)} entries but counts has {n}")
            for low, high in self.ranges:
                if not high > low:
                    raise ValueError(f"range [{low}, {high}] is empty: high must exceed low")
        if self.widths != "auto" and len(self.widths) != n:
            raise ValueError(f"widths has {len(self.widths)} entries but counts has {n}")
        if self.size > MAX_FEATURES:
            raise ValueError(f"counts {self.counts} make {self.size:.3g} features; at most {MAX_FEATURES:.0e} fit")
        return self

    @property
    def size(self) -> int:
        """Number of features: the product of the counts (a Python int, so it cannot overflow)."""
        return math.prod(self.counts)


class RewardConfig(StrictModel):
    """Eq. 3.1.6: r = -x' Q x - P u^2 over the observed physical variables."""

    state_weights: list[NonNegative] | list[list[float]] = Field(
        default_factory=lambda: [3.0, 0.3], description="Q: its diagonal, or the full matrix"
    )
    input_weight: NonNegative = Field(0.01, description="P")


class LearningConfig(StrictModel):
    """Algorithm 1's rates and exploration (Tables 3.2, 3.3)."""

    discount: Annotated[float, Field(gt=0, lt=1)] = 0.97
    trace_decay: Annotated[float, Field(ge=0, lt=1)] = Field(0.65, description="lambda")
    critic_rate: Positive = 0.5
    actor_rate: Positive = 0.0035
    exploration_variance: NonNegative = 0.5
    exploration_every: Count = 3
    exploration_decay: Annotated[float, Field(gt=0, le=1)] = Field(
        1.0, description="the variance is multiplied by this after every trial (1: constant, as in the thesis)"
    )
    min_exploration_variance: NonNegative = Field(0.0, description="floor of the decaying variance")
    trace_tolerance: Annotated[float, Field(gt=0, lt=1)] = Field(
        1e-4, description="trace entries with (lambda gamma)^age below this are dropped"
    )
    actor_lag: Annotated[int, Field(ge=0, le=8)] = Field(
        0,
        description="samples between an input and the first change it makes: the exploration actor (Eq. 2.1.16) "
        "pairs each TD error with the exploration of this many samples earlier (a plant with an input delay)",
    )
    trace_update: Literal["pending", "direct"] = Field(
        "pending",
        description="how Eq. 2.1.13 reaches theta: 'pending' keeps each trace entry's coefficient and adds it "
        "once it leaves the window (cheaper, same numbers); 'direct' adds every entry every step",
    )
    algorithm: str = Field(
        "ac",
        description="a learner of the table in segctl.rl.learners: 'ac' (Algorithm 1), 'er-ac' (with experience "
        "replay, Adam et al. 2012, [replay]), 'mlac' (model-learning actor-critic, Grondman et al. 2012, [model]), "
        "or one registered there",
    )


class ReplayConfig(StrictModel):
    """Experience replay (the learners that use it): transitions kept, replayed after each trial."""

    capacity: Annotated[int, Field(ge=0, le=100_000_000)] = Field(40_000, description="transitions kept (ring buffer)")
    updates: Annotated[int, Field(ge=0, le=10_000_000)] = Field(0, description="transitions replayed after each trial")
    critic_rate: Positive = Field(0.1, description="alpha_c of a replayed TD(0) update")
    actor_rate: Positive = Field(0.001, description="alpha_a of a replayed actor update")


class ModelConfig(StrictModel):
    """MLAC's process model: affine in u, linear in the critic's features, fitted by normalised LMS."""

    rate: Annotated[float, Field(gt=0, lt=2)] = Field(0.5, description="normalised LMS step (stable below 2)")
    critic_rate: NonNegative = Field(
        0.0, description="with replay: a TD(0) critic step on each replayed state's model transition under the "
        "current policy (0: off)",
    )


class TrialConfig(StrictModel):
    duration: Annotated[float, Field(gt=0, le=1e5)] = 8.0
    sample_time: SampleTime = 0.02
    start_state: list[float] = Field(default_factory=lambda: list(THESIS_START_STATE), min_length=4, max_length=4)
    random_first_input: bool = True

    @model_validator(mode="after")
    def _fits(self) -> "TrialConfig":
        if self.sample_time >= self.duration:
            raise ValueError(f"sample_time ({self.sample_time}) must be smaller than duration ({self.duration})")
        if self.duration / self.sample_time > MAX_STEPS_PER_TRIAL:
            raise ValueError(f"duration / sample_time = {self.duration / self.sample_time:.3g} steps; at most {MAX_STEPS_PER_TRIAL:.0e} fit a trial")
        return self


class BalanceConfig(StrictModel):
    """'Balanced': |alpha| < threshold throughout the last `window` seconds of a greedy trial."""

    window: Positive = 2.0
    threshold: Positive = 0.1


class TrainAcConfig(StrictModel):
    """`segctl train-ac`: Algorithm 1 (Algorithm 3 with `--encoder`)."""

    seed: Seed = 0
    trials: Count = 200
    eval_every: Count = Field(5, description="greedy evaluation every K trials")
    checkpoint_every: Count = 50
    observed: list[str] = Field(default_factory=lambda: ["alpha", "alpha_dot"], min_length=1, max_length=4)
    input_memory: list[Annotated[float, Field(ge=0, lt=1)]] = Field(
        default_factory=list, max_length=4,
        description="poles rho of first-order filters of the learner's own input, h+ = rho h + (1 - rho) u (zero at "
        "a trial's start), which the learner observes after `observed`: features.counts, ranges and widths have an "
        "entry for each (h stays within [-u_max, u_max]); the reward does not see them",
    )
    link_angle_filter: Annotated[float, Field(ge=0, lt=1)] = Field(
        0.0, description="c of a complementary filter the policy reads the measured link angle through, "
        "a = c (a + dt alpha_dot) + (1 - c) alpha (rl/kernel/link_filter.py): in every trial on the plant and "
        "the policy file; 0: none. Needs alpha and alpha_dot observed")
    features: FeatureConfig = Field(default_factory=FeatureConfig)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    learning: LearningConfig = Field(default_factory=LearningConfig)
    replay: ReplayConfig = Field(default_factory=ReplayConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    learner: dict[str, Any] = Field(
        default_factory=dict, description="the options of learning.algorithm's own learner (its table's `options`)"
    )
    trial: TrialConfig = Field(default_factory=TrialConfig)
    balance: BalanceConfig = Field(default_factory=BalanceConfig)
    segway: SegwayParameters = Field(default_factory=SegwayParameters)
    plant: PlantConfig = Field(default_factory=PlantConfig, description="the real trials' imperfections (segway/plant.py)")
    max_substep: Annotated[float, Field(ge=1e-7, le=1.0)] = Field(DEFAULT_MAX_SUBSTEP, description="largest RK4 sub-step (s)")
    integrator: Literal["dop853", "rk4"] = Field(
        DEFAULT_INTEGRATOR, description="'dop853': two 8th-order steps per 0.02 s (24 evaluations); 'rk4': 18 sub-steps (72)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> "TrainAcConfig":
        learner = learner_for(self.learning.algorithm)
        algorithm = learner.name
        if learner.replay == "required" and (self.replay.updates == 0 or self.replay.capacity == 0):
            raise ValueError(f"learning.algorithm = {algorithm!r} needs replay.updates > 0 and replay.capacity > 0")
        if learner.replay == "never" and self.replay.updates > 0:
            replaying = [name for name in learner_names() if learner_for(name).replay != "never"]
            raise ValueError(f"replay.updates > 0 needs a learner that replays ({', '.join(map(repr, replaying))}); "
                             f"{algorithm!r} replays nothing")
        if self.replay.updates > 0 and self.replay.capacity == 0:
            raise ValueError("replay.updates > 0 needs replay.capacity > 0")
        if self.model.critic_rate > 0 and (learner.online_actor != "model" or self.replay.updates == 0):
            raise ValueError("model.critic_rate > 0 needs learning.algorithm = 'mlac' and replay.updates > 0: "
                             "its updates run on replayed states")
        if self.learning.actor_lag > 0 and learner.online_actor != "exploration":
            raise ValueError(f"learning.actor_lag is for the exploration actor (Eq. 2.1.16); {algorithm!r} steps "
                             f"its actor by {learner.online_actor!r}")
        if learner.options is None and self.learner:
            raise ValueError(f"[learner] is for a learner's own options; {algorithm!r} has none")
        options = learner.parsed_options(self)
        if options is not None:  # every option written out, defaults included (config.json: fully resolved)
            self.learner = options.model_dump(mode="json")
        if learner.check is not None:
            learner.check(self)
        check_time_grid(self.trial.duration, self.trial.sample_time, self.max_substep, MAX_STEPS_PER_TRIAL, "trial.duration")
        unknown = [name for name in self.observed if name not in STATE_NAMES]
        if unknown:
            raise ValueError(f"observed variable(s) {unknown} do not exist; choose from {list(STATE_NAMES)}")
        if len(set(self.observed)) != len(self.observed):
            raise ValueError(f"observed variables repeat: {self.observed}")
        if self.link_angle_filter > 0 and "alpha" not in self.observed:
            raise ValueError("link_angle_filter filters the link angle the policy reads: alpha must be observed")
        q = self.reward.state_weights
        n = len(self.observed)
        size_ok = len(q) == n and (all(isinstance(v, (int, float)) for v in q) or all(len(row) == n for row in q))
        if not size_ok:
            raise ValueError(f"reward.state_weights must match the {n} observed variables {self.observed}")
        return self


class EvaluateConfig(StrictModel):
    """`segctl evaluate`: greedy rollouts against the saturated discrete LQR."""

    seed: Seed = 0
    random_starts: Annotated[int, Field(ge=0, le=100_000)] = 20
    max_start_angle: Annotated[float, Field(gt=0, le=3.141592653589793)] = Field(
        0.5, description="random starts: |alpha| up to this (rad), other variables zero"
    )
    lqr_beta_weight: NonNegative = Field(
        0.0, description="LQR only: weight on beta (0 drops it, as the reward does)"
    )
    horizon: Annotated[float, Field(gt=0, le=3600)] | None = Field(
        None, description="seconds per rollout (default: the training trial's); the trial's figure is reported too")
    plant: PlantConfig = Field(default_factory=PlantConfig, description="the plant rolled out on (segway/plant.py)")
    plant_draws: Annotated[int, Field(ge=1, le=10_000)] = Field(1, description="plants drawn per start")
    hold_after: Annotated[float, Field(ge=0, le=3600)] = Field(
        10.0, description="held: inside the balance band throughout, after this many seconds")


class SaePhase(StrictModel):
    optimiser: Literal["sgd", "adam", "lbfgs"] = "adam"
    learning_rate: Positive = 1e-3


class PretrainPhase(SaePhase):
    iterations: list[Annotated[int, Field(ge=0, le=10_000_000)]] = Field(
        default_factory=lambda: [5, 5], description="passes over the data for each encoder layer"
    )


class FinetunePhase(SaePhase):
    iterations: Annotated[int, Field(ge=0, le=10_000_000)] = 60


class SaeConfig(StrictModel):
    """`segctl train-sae`: the stacked auto-encoder of Algorithm 2."""

    seed: Seed = 0
    layers: list[Annotated[int, Field(ge=1, le=1_000_000)]] = Field(
        default_factory=lambda: [4, 64, 3], min_length=2, max_length=32, description="encoder sizes: input, hidden..., code"
    )
    activation: Activation = "tanh"
    normalisation: Literal["standard", "none"] = "standard"
    linear_path: bool = Field(
        False, description="a linear encoder/decoder beside the network, started at PCA with the network's part "
        "gated off: training starts where PCA ends (needs normalisation = 'standard')",
    )
    variable_weights: list[NonNegative] = Field(
        default_factory=lambda: [1.0, 1.0, 1.0, 1.0], min_length=4, max_length=4,
        description="reconstruction weight of alpha, beta, alpha_dot, beta_dot",
    )
    input_transform: Literal["none", "asinh"] = Field(
        "none", description="asinh: each variable x -> c asinh(x / c) before standardisation (sae/transform.py): "
        "linear below c, logarithmic above, so small motions weigh in the cost beside full swings")
    transform_scales: list[Positive] = Field(
        default_factory=lambda: [1.0, 1.0, 1.0, 1.0], min_length=4, max_length=4,
        description="c of the asinh transform for alpha, beta, alpha_dot, beta_dot (rad, rad, rad/s, rad/s)")
    weight_decay: NonNegative = Field(0.0, description="lambda of Eq. 2.2.30")
    cost: Literal["mean", "eq-2.2.30"] = Field(
        "mean", description="reconstruction term: mean over all elements, or Eq. 2.2.30's (1/m) sum 1/2 ||x^ - x||^2 "
        "(d/2 = 2 times larger for the 4-D state, so lambda weighs half as much)",
    )
    input_noise: NonNegative = Field(
        0.0, description="denoising: std of Gaussian noise added to the normalised inputs while training"
    )
    pretrain: PretrainPhase = Field(default_factory=PretrainPhase)
    finetune: FinetunePhase = Field(default_factory=FinetunePhase)
    batch_size: Annotated[int, Field(ge=1, le=1_000_000_000)] | Literal["full"] = Field(256, description="mini-batch size, or 'full'")
    chunk_size: Annotated[int, Field(ge=1, le=1_000_000_000)] | None = Field(
        None, description="accumulate each batch's gradient over chunks of this many samples (memory)"
    )
    dtype: Literal["float32", "float64"] = "float32"
    device: Literal["auto", "cpu", "cuda"] = "auto"
    gradient: Literal["auto", "manual", "autograd"] = Field(
        "auto", description="how the gradient is taken: 'manual' (written-out backpropagation, fewer passes over the "
        "activations), 'autograd' (torch's), 'auto' (manual unless linear_path, which needs autograd)",
    )
    checkpoint_every: Count = Field(10, description="iterations between checkpoints")
    max_samples: Annotated[int, Field(ge=2, le=1_000_000_000)] | None = Field(None, description="use at most this many samples (evenly spaced)")

    @model_validator(mode="after")
    def _consistent(self) -> "SaeConfig":
        if self.layers[0] != len(STATE_NAMES):
            raise ValueError(f"layers must start with the state dimension {len(STATE_NAMES)}, not {self.layers[0]}")
        if self.layers[-1] > self.layers[0]:
            raise ValueError(f"code size {self.layers[-1]} is larger than the input ({self.layers[0]}): nothing is compressed")
        if len(self.pretrain.iterations) != len(self.layers) - 1:
            raise ValueError(
                f"pretrain.iterations needs {len(self.layers) - 1} entries (one per encoder layer), has {len(self.pretrain.iterations)}"
            )
        if self.linear_path and self.normalisation != "standard":
            raise ValueError("linear_path starts at PCA of standardised inputs: it needs normalisation = 'standard'")
        if self.linear_path and self.gradient == "manual":
            raise ValueError("gradient = 'manual' covers plain chains of layers; linear_path needs 'auto' or 'autograd'")
        return self


class SaeEvaluateConfig(StrictModel):
    """`segctl evaluate <train-sae run> --data <collect run>`."""

    seed: Seed = 0
    probe_degree: Annotated[int, Field(ge=1, le=5)] = Field(
        3, description="polynomial degree of the probe that recovers each variable from the code"
    )


class ReportConfig(StrictModel):
    """`segctl report`: which runs the page covers."""

    runs: list[str] = Field(default_factory=list)


class _Range(StrictModel):
    """A [low, high] range, ordered, above zero when sampled on a log scale."""

    @model_validator(mode="after")
    def _ordered(self) -> "_Range":
        low, high, log = getattr(self, "low"), getattr(self, "high"), getattr(self, "log")
        if low > high:
            raise ValueError(f"low ({low}) exceeds high ({high})")
        if log and low <= 0:
            raise ValueError(f"a log range must lie above zero, got [{low}, {high}]")
        return self


class FloatRange(_Range):
    """A float in [low, high], sampled uniformly or (log) log-uniformly."""

    kind: Literal["float"] = "float"
    low: float
    high: float
    log: bool = False


class IntRange(_Range):
    """An integer in [low, high]."""

    kind: Literal["int"]
    low: int
    high: int
    log: bool = False


class Choices(StrictModel):
    """One of a list of values (numbers, strings, booleans or lists of them)."""

    kind: Literal["choice"]
    choices: list[Any] = Field(min_length=1, max_length=1000)


Dimension = Annotated[FloatRange | IntRange | Choices, Field(discriminator="kind")]
Objective = Literal["first_balanced_trial", "return_ratio", "seconds_to_balance", "evaluation_unheld",
                    "evaluation_return_ratio", "train_mse", "validation_mse", "seconds"]
EVALUATION_OBJECTIVES = ("evaluation_unheld", "evaluation_return_ratio")
"""From the sweep's `evaluation` of each seed's final policy (segctl/evaluation.py): the fraction of its
rollouts not held, and the median ratio of its return to the LQR's over them."""
OBJECTIVES_OF = {
    "train-ac": ("first_balanced_trial", "return_ratio", "seconds_to_balance", *EVALUATION_OBJECTIVES),
    "train-sae": ("train_mse", "validation_mse", "seconds"),
}
"""What each base command produces: a sweep's objectives must be among its command's."""


class SweepConfig(StrictModel):
    """`segctl sweep`: a multi-objective search over a train-ac preset (Optuna)."""

    seed: Seed = Field(0, description="the sampler's seed")
    command: Literal["train-ac", "train-sae"] = Field("train-ac", description="what each configuration runs")
    base: str = Field("configs/ac-link.toml", description="the preset (of `command`) every configuration starts from")
    data: str | None = Field(None, description="train-sae: the collect run (or data.h5) to train on")
    validation: str | None = Field(None, description="train-sae: the collect run to validate on")
    set: list[str] = Field(default_factory=list, max_length=100, description="fixed --set overrides of the base")
    encoder: str | None = Field(None, description="a train-sae run: configurations run as train-ac --encoder")
    evaluation: EvaluateConfig | None = Field(None, description="train-ac: each seed's final policy evaluated so "
                                              "(segctl evaluate's table), for the objectives evaluation_unheld and "
                                              "evaluation_return_ratio (a realistic plant's draws over a minute, say)")
    space: dict[str, Dimension] = Field(min_length=1, max_length=50, description="config key -> range or choices")
    seeds: list[Seed] = Field(default_factory=lambda: list(range(5)), min_length=1, max_length=100)
    holdout_seeds: list[Seed] = Field(default_factory=lambda: list(range(1000, 1010)), max_length=1000)
    objectives: list[Objective] = Field(default_factory=lambda: ["first_balanced_trial"], min_length=1, max_length=3)
    trials: Annotated[int, Field(ge=1, le=100_000)] = Field(20, description="configurations to try")
    sampler: Literal["auto", "tpe", "nsga2", "grid", "random"] = Field(
        "auto", description="auto: TPE for one objective, NSGA-II for several")
    front_size: Annotated[int, Field(ge=1, le=50)] = Field(5, description="Pareto configurations checked on hold-out seeds")
    heartbeat_seconds: Annotated[int, Field(ge=1, le=3600)] = Field(
        20, description="a database storage: how often a running configuration says it is alive")
    stale_seconds: Annotated[int, Field(ge=2, le=86_400)] = Field(
        90, description="a configuration silent this long is failed and queued again (its machine is taken as dead)")
    storage_patience_seconds: Annotated[float, Field(ge=0, le=86_400)] = Field(
        120.0, description="how long an unreachable storage is retried (with backoff) before the sweep fails")

    @model_validator(mode="before")
    @classmethod
    def _float_by_default(cls, data: Any) -> Any:
        """A range without `kind` is a float range; one with `choices` is a choice."""
        if isinstance(data, dict) and isinstance(data.get("space"), dict):
            space = {}
            for key, value in data["space"].items():
                if isinstance(value, dict) and "kind" not in value:
                    value = {"kind": "choice" if "choices" in value else "float", **value}
                space[key] = value
            data = {**data, "space": space}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> "SweepConfig":
        if len(set(self.seeds)) != len(self.seeds) or len(set(self.holdout_seeds)) != len(self.holdout_seeds):
            raise ValueError("seeds and holdout_seeds must not repeat")
        overlap = sorted(set(self.seeds) & set(self.holdout_seeds))
        if overlap:
            raise ValueError(f"seeds and holdout_seeds overlap in {overlap}: hold-out seeds are never tuned on")
        if len(set(self.objectives)) != len(self.objectives):
            raise ValueError(f"objectives repeat: {self.objectives}")
        foreign = [o for o in self.objectives if o not in OBJECTIVES_OF[self.command]]
        if foreign:
            raise ValueError(f"{self.command} does not produce the objective(s) {foreign}; it produces "
                             f"{', '.join(OBJECTIVES_OF[self.command])}")
        evaluated = [o for o in self.objectives if o in EVALUATION_OBJECTIVES]
        if evaluated and self.evaluation is None:
            raise ValueError(f"the objective(s) {evaluated} need an [evaluation] table (horizon, plant, plant_draws, "
                             "random_starts)")
        if self.command == "train-sae" and self.data is None:
            raise ValueError("a train-sae sweep needs `data` (a collect run or data.h5)")
        if "validation_mse" in self.objectives and self.validation is None:
            raise ValueError("the objective validation_mse needs `validation` (a collect run)")
        if self.command == "train-ac" and (self.data or self.validation):
            raise ValueError("`data` and `validation` are for train-sae sweeps")
        seeded = [key for key in self.space if key == "seed"] + [o for o in self.set if o.split("=")[0].strip() == "seed"]
        if seeded:
            raise ValueError("`seed` cannot be searched or set in a sweep: each configuration runs on the tuning "
                             "`seeds` and the front on `holdout_seeds`; set those instead")
        if self.stale_seconds <= self.heartbeat_seconds:
            raise ValueError(f"stale_seconds ({self.stale_seconds}) must exceed heartbeat_seconds "
                             f"({self.heartbeat_seconds}), or live configurations would be taken as dead")
        if self.sampler == "grid" and any(isinstance(d, FloatRange) for d in self.space.values()):
            raise ValueError("the grid sampler needs choices or int ranges, not float ranges")
        return self
