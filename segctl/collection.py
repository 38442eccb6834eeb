"""Closed-loop data collection (thesis Section 4.1.2): episodes of the observer-based LQR.

Takes a `CollectConfig`, returns plain arrays (`CollectedData`); knows nothing of files or the run
store. It lives beside config.py and data.py, which it uses, not in segway/, which uses neither.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from segctl.config import CollectConfig
from segctl.data import CollectedData
from segctl.segway.control import (
    FeedbackController,
    design_controller,
    simulate_closed_loop,
)
from segctl.segway.dynamics import INTEGRATORS, integrator_steps
from segctl.segway.plant import PlantDraw, draw_plant
from segctl.segway.references import reference_with_rate

PLANT_STREAM = 3
"""The collection's plant stream (train-ac's trials and evaluations use 1 and 2): the ideal plant draws nothing."""


def controller_for(config: CollectConfig) -> FeedbackController:
    c = config.controller
    return design_controller(
        config.segway,
        config.sample_time,
        np.array(c.state_weights),
        c.input_weight,
        np.array(c.process_noise),
        np.array(c.measurement_noise),
    )


def held_noise(rng: np.random.Generator, samples: int, std: float, hold: int) -> np.ndarray:
    """Gaussian excitation with each value held for `hold` samples (zero-order hold)."""
    values = rng.normal(0.0, std, size=-(-samples // hold)) if std > 0 else np.zeros(-(-samples // hold))
    return np.repeat(values, hold)[:samples]


def episode_plant(config: CollectConfig, episode: int, samples: int) -> PlantDraw | None:
    """Episode `episode`'s plant (segway/plant.py), from its own stream of the seed; None on the ideal plant.
    The observer measures the angles only: the plant's rates, and its gyro bias, play no part here."""
    if config.plant.ideal:
        return None
    rng = np.random.default_rng([config.seed, PLANT_STREAM, episode])
    return draw_plant(config.segway, config.plant, config.sample_time, samples - 1, rng)


def collect(
    config: CollectConfig, on_episode: Callable[[int], None] | None = None
) -> CollectedData:
    """Simulate `config.episodes` closed-loop episodes and stack them."""
    rng = np.random.default_rng(config.seed)
    controller = controller_for(config)
    samples = int(round(config.duration / config.sample_time))
    time = np.arange(samples) * config.sample_time
    reference, reference_rate = reference_with_rate(config.reference, time)
    substeps = integrator_steps(config.sample_time, config.integrator, config.max_substep)
    p = config.segway.as_array()
    c = config.controller
    parts: list[CollectedData] = []
    falling = set(range(config.episodes - int(round(config.falling_fraction * config.episodes)), config.episodes))
    for episode in range(config.episodes):
        spread = np.array(config.initial_state_spread)
        initial = np.array(config.initial_state) + rng.uniform(-1.0, 1.0, 4) * spread
        noise = rng.normal(size=(samples, 2)) * np.array(c.measurement_noise_std)
        excitation = held_noise(rng, samples, c.excitation_std, c.excitation_hold)
        controller_on = np.full(samples, episode not in falling, dtype=np.bool_)
        plant = episode_plant(config, episode, samples)
        if plant is not None:
            noise = noise + plant.noise[:samples, :2]
        states, estimates, inputs = simulate_closed_loop(
            initial, np.zeros(4), reference, reference_rate, noise, excitation, controller_on,
            controller.ad, controller.bd, controller.lqr_gain, controller.observer_gain,
            config.sample_time, substeps, p if plant is None else plant.segway, INTEGRATORS.index(config.integrator),
            np.zeros(2) if plant is None else plant.quantum, np.zeros(0 if plant is None else plant.delay),
            0.0 if plant is None else plant.dead_band,
        )
        parts.append(
            CollectedData(time, states, estimates, inputs, reference, np.full(samples, episode, dtype=np.int32))
        )
        if on_episode is not None:
            on_episode(episode)
    return CollectedData(*(np.concatenate([getattr(part, f) for part in parts]) for f in CollectedData.__dataclass_fields__))


def collection_summary(data: CollectedData, settle_time: float = 5.0) -> dict[str, float]:
    """Headline figures of `segctl collect` (see issue 2).

    estimation_error_ratio: per state variable, the observer's RMS error after
    `settle_time` divided by that variable's RMS; the worst variable is reported.
    """
    settled = data.time >= settle_time
    if not settled.any():
        settled = np.ones_like(settled)
    error = data.state_estimate[settled] - data.state[settled]
    error_rms = np.sqrt(np.mean(error**2, axis=0))
    state_rms = np.sqrt(np.mean(data.state[settled] ** 2, axis=0))
    ratios = error_rms / np.maximum(state_rms, 1e-12)
    tracking = data.state[:, 1] - data.reference
    return {
        "tracking_rms": float(np.sqrt(np.mean(tracking**2))),
        "reference_rms": float(np.sqrt(np.mean(data.reference**2))),
        "estimation_error_ratio": float(ratios.max()),
        "estimation_error_ratio_per_variable": {
            name: float(r) for name, r in zip(("alpha", "beta", "alpha_dot", "beta_dot"), ratios)
        },
        "peak_abs_alpha": float(np.max(np.abs(data.state[:, 0]))),
        "peak_abs_u": float(np.max(np.abs(data.input))),
        "samples": int(len(data.time)),
    }
