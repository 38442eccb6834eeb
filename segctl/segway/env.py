"""Gymnasium environments `segctl/Segway-v1` (and `-v0`): the link + wheel segway of thesis Section 3.1.

## Observation
v1: the `observed` variables, in that order, as float64 (alpha wrapped to [-pi, pi)): what a
learner of that task may see, so `observed=["alpha", "alpha_dot"]` gives the link-only task.
v0: always the full state `[alpha, beta, alpha_dot, beta_dot]` (rad, rad, rad/s, rad/s), whatever
`observed` says. Both put the full state in `info["state"]`.

## Action
Box(-1, 1, (1,)); the input is u = u_max * action with u_max = 5 (motor voltage
V = N_s / u_max * u, segway-model.md).

## Reward
Eq. 3.1.6, r = -x' Q x - P u^2, over the `observed` variables of the next state, with
alpha wrapped. Defaults: link + wheel velocity, Q = diag(3, 0.1, 0.1), P = 0.01 (Eq. 3.1.14).

## Start state and episode end
[-pi/8, 0, 0, 0] unless `reset(options={"state": [alpha, beta, alpha_dot, beta_dot]})`.
One step is 0.02 s; truncated after 400 steps (8 s); never terminated: there is no floor,
a fallen link swings down and hangs at |alpha| = pi.

## Dynamics
`integrator`: "rk4" (18 sub-steps per 0.02 s, the default) or "dop853" (two fixed 8th-order
steps, a third of the derivative evaluations); both within 1e-4 of a tight DOP853 reference.

## Plant
`plant`: a `PlantConfig` (or its dict; segway/plant.py), the ideal plant by default. Each reset
draws the episode's parameters, gyro bias and measurement noise from the env's generator (seed it
with `reset(seed=...)`); the observation and the reward are then of what the sensors report, the
input reaches the motor through the delay and the dead zone, and `info["state"]` stays the true
state. On the ideal plant nothing is drawn and every number is as before.

## Version history
- v1: the observation is the `observed` variables (v0 gave the full state for every task, so an
  agent asked to balance with link-only sensing also saw the wheel velocity).
- v0: first version; the `integrator` argument added later, its default unchanged.

## Registration
Importing segctl registers both (at once if gymnasium is loaded, otherwise when it is).
Gymnasium 1.x has no entry-point plugins (they were removed in 1.0), so from another program
`gymnasium.make("segctl:segctl/Segway-v1", ...)` imports segctl first: Gymnasium's own
`module:id` form for third-party environments.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from segctl.segway.dynamics import (
    DEFAULT_INTEGRATOR,
    DEFAULT_MAX_SUBSTEP,
    INTEGRATORS,
    U_MAX_INDEX,
    integrate,
    integrator_steps,
)
from segctl.segway.parameters import SegwayParameters
from segctl.segway.plant import PlantConfig, PlantDraw, applied_input, draw_plant, ideal_draw, measure_into
from segctl.segway.reward import (
    observed_indices,
    quadratic_reward,
    weight_matrix,
    wrapped,
)

THESIS_START_STATE = (-np.pi / 8, 0.0, 0.0, 0.0)
LINK_WHEEL_OBSERVED = ("alpha", "alpha_dot", "beta_dot")


class SegwayEnv(gym.Env[np.ndarray, np.ndarray]):
    """The segway as a Gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        observed: tuple[str, ...] | list[str] = LINK_WHEEL_OBSERVED,
        state_weights: list[float] | list[list[float]] | None = None,
        input_weight: float = 0.01,
        sample_time: float = 0.02,
        max_steps: int = 400,
        start_state: tuple[float, ...] | list[float] = THESIS_START_STATE,
        parameters: SegwayParameters | dict[str, float] | None = None,
        max_substep: float = DEFAULT_MAX_SUBSTEP,
        integrator: str = DEFAULT_INTEGRATOR,
        observation: str = "observed",
        plant: PlantConfig | dict[str, Any] | None = None,
    ) -> None:
        if observation not in ("observed", "state"):
            raise ValueError(f"observation must be 'observed' (v1) or 'state' (v0), got {observation!r}")
        self.observation = observation
        self.observed = tuple(observed)
        if not self.observed:
            raise ValueError("observed must name at least one of alpha, beta, alpha_dot, beta_dot")
        self.indices = observed_indices(self.observed)
        default_q = {3: [3.0, 0.1, 0.1], 2: [3.0, 0.3]}.get(len(self.indices), [1.0] * len(self.indices))
        self.q = weight_matrix(state_weights if state_weights is not None else default_q, len(self.indices))
        self.input_weight = float(input_weight)
        if not (math.isfinite(self.input_weight) and self.input_weight >= 0):
            raise ValueError(f"input_weight must be a finite number >= 0, got {input_weight!r}")
        if not (math.isfinite(sample_time) and sample_time > 0):
            raise ValueError(f"sample_time must be a finite number > 0, got {sample_time!r}")
        if int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"max_steps must be a whole number >= 1, got {max_steps!r}")
        self.sample_time = float(sample_time)
        self.max_steps = int(max_steps)
        self.start_state = np.asarray(start_state, dtype=np.float64)
        if isinstance(parameters, dict):
            parameters = SegwayParameters(**parameters)
        self.parameters = parameters or SegwayParameters()
        self._p = self.parameters.as_array()
        self.u_max = self.parameters.max_input
        self._substeps = integrator_steps(self.sample_time, integrator, max_substep)
        self._integrator = INTEGRATORS.index(integrator)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = np.array([np.pi, np.inf, np.inf, np.inf])
        if observation == "observed":
            high = high[self.indices]
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float64)
        self.plant = PlantConfig.model_validate(plant) if isinstance(plant, dict) else (plant or PlantConfig())
        self.draw: PlantDraw = ideal_draw(self._p)
        self.state = self.start_state.copy()
        self._episode_start = self.state.copy()
        self.measured = self.state.copy()
        self.steps = 0
        self._start_plant()

    def _start_plant(self) -> None:
        """The episode's plant: a fresh draw (none on the ideal plant), its delay line empty, its sensors started."""
        if not self.plant.ideal:
            self.draw = draw_plant(self.parameters, self.plant, self.sample_time, self.max_steps, self.np_random)
        self._delay_line = np.zeros(self.draw.delay)
        self._previous_angles = np.zeros(2)
        self._measure()

    def _measure(self) -> None:
        if self.draw.sensing:
            measure_into(self.state, self.steps, self.draw.noise, self.draw.bias, self.draw.quantum,
                         self.draw.difference, self._previous_angles, self.sample_time, self.measured)
        else:
            self.measured = self.state.copy()

    def _observation(self) -> np.ndarray:
        state = self.measured.copy()
        state[0] = wrapped(state[0])
        return state[self.indices] if self.observation == "observed" else state

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict such as {{'state': [alpha, beta, alpha_dot, beta_dot]}}, "
                             f"got {type(options).__name__}")
        start = (options or {}).get("state", self.start_state)
        start = np.asarray(start, dtype=np.float64)
        if start.shape != (4,) or not np.all(np.isfinite(start)):
            raise ValueError("options['state'] must be 4 finite numbers [alpha, beta, alpha_dot, beta_dot]")
        self.state = start.copy()
        self._episode_start = start.copy()
        self.steps = 0
        self._start_plant()
        return self._observation(), {"state": self.state.copy()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        values = np.asarray(action, dtype=np.float64).reshape(-1)
        if values.shape != (1,) or not np.isfinite(values[0]):
            raise ValueError(f"action must be one finite number in [-1, 1] (the input over u_max), got {action!r}")
        u = self.u_max * float(np.clip(values[0], -1.0, 1.0))
        draw = self.draw
        motor = applied_input(u, self.steps, self._delay_line, draw.dead_band, draw.segway[U_MAX_INDEX]) if (
            draw.delay or draw.dead_band) else u
        self.state = integrate(self.state, motor, self.sample_time, self._substeps, self._integrator, draw.segway)
        if not np.isfinite(self.state).all():
            raise ValueError(f"the segway's state became non-finite after {self.steps + 1} steps from "
                             f"{self._episode_start.tolist()}: a start or an action beyond what it can integrate")
        self.steps += 1
        if self.steps >= self.draw.noise.shape[0] and self.draw.noise.shape[0]:  # past the drawn noise: draw more
            extra = self.np_random.standard_normal(self.draw.noise.shape) * np.asarray(self.plant.noise_std)
            self.draw = self.draw._replace(noise=np.concatenate([self.draw.noise, extra]))
        self._measure()
        reward = quadratic_reward(self.measured, u, self.indices, self.q, self.input_weight)
        true_reward = quadratic_reward(self.state, u, self.indices, self.q, self.input_weight) if (
            self.draw.sensing) else reward
        truncated = self.steps >= self.max_steps
        info = {"state": self.state.copy(), "u": u, "true_reward": float(true_reward)}
        return self._observation(), float(reward), False, truncated, info
