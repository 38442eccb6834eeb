"""The control engineer's baseline: least-squares identification and the LQR of the identified model."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from segctl.config import TrainAcConfig, read_toml, validate_config
from segctl.rl.policies.policy import env_for
from segctl.rl.policies.sysid import SysidLqr, fit_linear_model
from segctl.segway.reward import weight_matrix


def test_fit_recovers_a_known_linear_system_and_equals_a_direct_least_squares() -> None:
    rng = np.random.default_rng(3)
    a_true = np.array([[1.0, 0.02, 0.0], [0.3, 0.98, 0.01], [-0.1, 0.0, 0.95]])
    b_true = np.array([0.0, 0.05, -0.2])
    states = rng.normal(size=(200, 3))
    inputs = rng.uniform(-5, 5, 200)
    following = states @ a_true.T + np.outer(inputs, b_true)
    a_fit, b_fit = fit_linear_model(states, inputs, following)
    np.testing.assert_allclose(a_fit, a_true, atol=1e-12)
    np.testing.assert_allclose(b_fit, b_true, atol=1e-12)
    noisy = following + rng.normal(0, 0.01, following.shape)
    a_fit, b_fit = fit_linear_model(states, inputs, noisy)
    theta, *_ = np.linalg.lstsq(np.hstack([states, inputs[:, None]]), noisy, rcond=None)
    np.testing.assert_allclose(np.hstack([a_fit, b_fit[:, None]]), theta.T, atol=1e-10)


def test_fit_refuses_data_that_do_not_determine_the_model() -> None:
    with pytest.raises(ValueError, match="3 transitions do not determine a model of 3 variables"):
        fit_linear_model(np.ones((3, 3)), np.ones(3), np.ones((3, 3)))
    with pytest.raises(ValueError, match="must be"):
        fit_linear_model(np.ones((5, 3)), np.ones(4), np.ones((5, 3)))


def recipe(preset: str, seed: int) -> SysidLqr:
    config = validate_config(TrainAcConfig, read_toml(CONFIGS / preset))
    return SysidLqr(env_for(config), tuple(config.observed), weight_matrix(config.reward.state_weights, len(config.observed)),
                    config.reward.input_weight, np.array(config.trial.start_state), seed)


@pytest.mark.learning
def test_link_wheel_balances_from_the_first_identification_trial() -> None:
    for seed in range(3):
        learner = recipe("ac-link-wheel.toml", seed)
        first = learner.next_trial()
        assert first["identification"]
        assert first["greedy_balanced"], seed
        second = learner.next_trial()
        assert not second["identification"] and second["greedy_balanced"]


@pytest.mark.learning
def test_link_only_fails_where_the_wheel_velocity_is_not_observed() -> None:
    learner = recipe("ac-link.toml", 0)
    records = [learner.next_trial() for _ in range(5)]
    assert not any(record["greedy_balanced"] for record in records)


def test_same_seed_same_trials() -> None:
    runs = [recipe("ac-full.toml", 1), recipe("ac-full.toml", 1)]
    first, again = ([run.next_trial()["greedy_return"] for _ in range(2)] for run in runs)
    assert first == again
