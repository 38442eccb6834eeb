"""The observer-based feedback controller of Section 4.1.2 on the nonlinear segway."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from segctl.collection import collect, collection_summary
from segctl.config import CollectConfig, apply_overrides, read_toml, validate_config
from segctl.segway.control import discrete_lqr, discretise, linearise
from segctl.segway.parameters import SegwayParameters

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_discrete_lqr_stabilises_the_linear_model() -> None:
    a_matrix, b_vector = linearise(SegwayParameters())
    ad, bd = discretise(a_matrix, b_vector, 0.02)
    assert np.max(np.abs(np.linalg.eigvals(ad))) > 1  # open loop is unstable
    gain = discrete_lqr(ad, bd, np.diag([3.0, 1e-6, 0.3, 0.0]), 0.01)
    closed = ad - np.outer(bd, gain)
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1


@pytest.mark.parametrize("preset", ["collect.toml", "collect-chirp.toml"])
def test_presets_balance_track_and_estimate(preset: str) -> None:
    config = validate_config(CollectConfig, read_toml(CONFIGS / preset))
    data = collect(config)
    summary = collection_summary(data)
    assert data.state.shape == (20000, 4)
    assert summary["peak_abs_alpha"] < 0.3
    assert summary["estimation_error_ratio"] <= 0.05
    # the wheel follows the reference: small error and a near-perfect correlation
    assert summary["tracking_rms"] < 0.2 * summary["reference_rms"]
    assert np.corrcoef(data.state[:, 1], data.reference)[0, 1] > 0.97


def test_observer_copes_with_measurement_noise() -> None:
    data = {"controller": {"measurement_noise_std": [1e-3, 1e-3], "measurement_noise": [1e-6, 1e-6]}}
    config = validate_config(CollectConfig, data)
    summary = collection_summary(collect(config))
    assert summary["peak_abs_alpha"] < 0.3
    assert summary["estimation_error_ratio"] <= 0.2


def test_episodes_start_from_seeded_random_states() -> None:
    overrides = ["episodes=3", "duration=1.0", "initial_state_spread=[0.2, 1.0, 0.5, 0.5]"]
    config = validate_config(CollectConfig, apply_overrides({}, overrides))
    first, again = collect(config), collect(config)
    starts = first.state[first.time == 0]
    assert starts.shape == (3, 4) and len({tuple(s) for s in starts}) == 3
    np.testing.assert_array_equal(first.state, again.state)
    assert np.all(np.abs(starts[:, 0]) <= 0.2)
    np.testing.assert_array_equal(np.unique(first.episode), [0, 1, 2])


def test_excitation_widens_the_input() -> None:
    quiet = collect(validate_config(CollectConfig, {"duration": 2.0}))
    excited = collect(validate_config(CollectConfig, {"duration": 2.0, "controller": {"excitation_std": 1.0}}))
    assert np.std(excited.input) > 2 * np.std(quiet.input)
