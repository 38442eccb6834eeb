"""The Gymnasium environments segctl/Segway-v1 (observed variables) and -v0 (the full state)."""

from __future__ import annotations

import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import segctl
from segctl.segway.dynamics import rk4_step, substeps_for
from segctl.segway.parameters import SegwayParameters


def test_registered_on_import_and_passes_check_env() -> None:
    assert segctl.ENV_ID in gymnasium.registry
    env = gymnasium.make(segctl.ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("order", ["import segctl, gymnasium", "import gymnasium, segctl"])
def test_registered_whichever_is_imported_first(order: str) -> None:
    code = f"{order}\nenv = gymnasium.make(segctl.ENV_ID)\nprint(env.reset()[0][0])"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert float(result.stdout) == pytest.approx(-np.pi / 8)


def test_start_state_reward_and_truncation() -> None:
    env = gymnasium.make(segctl.ENV_ID, observed=["alpha", "alpha_dot"], state_weights=[3.0, 0.3], input_weight=0.01)
    observation, info = env.reset(seed=0)
    np.testing.assert_allclose(observation, [-np.pi / 8, 0])  # link-only: the agent sees alpha, alpha_dot
    np.testing.assert_allclose(info["state"], [-np.pi / 8, 0, 0, 0])
    assert env.observation_space.shape == (2,)
    p = SegwayParameters().as_array()
    expected_state = rk4_step(np.array([-np.pi / 8, 0, 0, 0]), 2.5, 0.02, substeps_for(0.02), p)
    observation, reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
    np.testing.assert_allclose(observation, expected_state[[0, 2]])
    np.testing.assert_allclose(info["state"], expected_state)
    assert reward == pytest.approx(-(3.0 * expected_state[0] ** 2 + 0.3 * expected_state[2] ** 2) - 0.01 * 2.5**2)
    steps = 1
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.array([0.0], dtype=np.float32))
        steps += 1
    assert steps == 400 and truncated and not terminated


def test_version_0_observes_the_full_state_whatever_is_observed() -> None:
    env = gymnasium.make("segctl/Segway-v0", observed=["alpha", "alpha_dot"], state_weights=[3.0, 0.3])
    observation, _ = env.reset(options={"state": [0.1, 1.0, 0.5, -0.5]})
    np.testing.assert_allclose(observation, [0.1, 1.0, 0.5, -0.5])
    assert env.observation_space.shape == (4,)
    check_env(env.unwrapped, skip_render_check=True)


def test_made_from_another_program_by_module_and_id() -> None:
    code = ("import gymnasium\nenv = gymnasium.make('segctl:segctl/Segway-v1', observed=['alpha', 'alpha_dot'], "
            "state_weights=[3.0, 0.3])\nprint(env.observation_space.shape)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "(2,)"


def test_reset_options_state_and_wrapping() -> None:
    env = gymnasium.make(segctl.ENV_ID, observed=["alpha", "beta", "alpha_dot", "beta_dot"],
                         state_weights=[1.0, 0.0, 1.0, 1.0])
    observation, _ = env.reset(options={"state": [3 * np.pi / 2, 1.0, 0.5, -0.5]})
    np.testing.assert_allclose(observation, [-np.pi / 2, 1.0, 0.5, -0.5])
    with pytest.raises(ValueError):
        env.reset(options={"state": [0.0, 1.0]})


def test_fallen_link_hangs_at_pi_without_floor() -> None:
    env = gymnasium.make(segctl.ENV_ID)
    env.reset(options={"state": [0.5, 0, 0, 0]})
    alphas = []
    for _ in range(400):
        observation, *_ = env.step(np.array([0.0], dtype=np.float32))
        alphas.append(abs(observation[0]))
    assert max(alphas) > 3.0  # swings through the bottom: no floor stops it
