"""Integral action on the wheel (`learner.wheel_integral`, rl/kernel/wheel_integral.py): the command the kernel
makes, the same in the policy file `segctl evaluate` runs, the gain the identified model gives, and the drift
a gyro bias leaves that it takes away."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from segctl.config import TrainAcConfig, load_config
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.learners.mbac.linear_start import centre_values, identified_wheel_integral, identify
from segctl.rl.policies.policy import RbfPolicy, env_for, load_policy, rollout, save_policy
from segctl.rl.training import learner_settings
from segctl.segway.control import delayed_lqr, discretise, linearise

LINK_WHEEL = CONFIGS / "mbac-link-wheel.toml"
INTEGRAL = ["learner.wheel_integral=0.01"]


def learner_with(gains: np.ndarray, wheel_integral: float, more: list[str] | None = None) -> tuple[ActorCritic, TrainAcConfig]:
    """A link + wheel learner whose actor is the linear design `gains` and whose integral's gain is given."""
    config = load_config(TrainAcConfig, LINK_WHEEL, [*INTEGRAL, *(more or [])])
    settings = learner_settings(config)
    learner = ActorCritic(settings)
    learner.actor[:] = centre_values(settings.grid, gains, config.segway.max_input, saturated=False)
    learner.arrays["wheel_integral"][0] = wheel_integral
    return learner, config


def exact_gains(config: TrainAcConfig) -> np.ndarray:
    """The exact model's LQR on (alpha, alpha_dot, beta_dot), the reward's Q and P."""
    a, b = linearise(config.segway)
    kept = np.array([0, 2, 3])
    ad, bd = discretise(a[np.ix_(kept, kept)], b[kept], config.trial.sample_time)
    return delayed_lqr(ad, bd, np.diag(config.reward.state_weights), config.reward.input_weight, 0)


def test_a_zero_actor_commands_minus_the_gain_times_the_wheel_rates_summed() -> None:
    learner, config = learner_with(np.zeros(3), -0.01)
    start = np.array([0.0, 0.0, 0.0, 3.0])  # the wheel turning, the link upright
    trial = learner.trial(start, np.zeros(401), None, learn=False)
    sums = np.concatenate([[0.0], np.cumsum(trial.states[:-2, 3])])  # the rates before each step
    np.testing.assert_allclose(trial.inputs, np.clip(0.01 * sums, -5, 5), rtol=1e-12, atol=1e-12)
    assert np.abs(trial.inputs).max() > 0.1  # it acted


def test_the_policy_file_acts_as_the_kernel_and_carries_the_gain(tmp_path) -> None:
    """Greedy in the kernel (train-ac's evaluations) and through policy.npz in `segctl evaluate`'s rollout: the
    same inputs, on a plant with sensors (the sum is of what they report)."""
    learner, config = learner_with(exact_gains(load_config(TrainAcConfig, LINK_WHEEL, [])), -0.002)
    settings = learner.settings
    policy = RbfPolicy(settings.grid, learner.actor, learner.critic, tuple(config.observed), 5.0, settings.encoder, {},
                       np.zeros(0), wheel_integral=learner.wheel_integral)
    save_policy(tmp_path / "policy.npz", policy)
    loaded = load_policy(tmp_path / "policy.npz")
    assert loaded.wheel_integral == -0.002
    env = env_for(config, horizon=8.0)
    start = np.array(config.trial.start_state)
    np.testing.assert_allclose(rollout(loaded, env, start).inputs, learner.greedy_trial(start).inputs, atol=1e-9)
    arrays = dict(np.load(tmp_path / "policy.npz"))
    arrays["wheel_integral"] = np.array([np.nan])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match="a wheel integral's gain is a finite number"):
        load_policy(tmp_path / "bad.npz")


def identified_on_the_exact_model(config: TrainAcConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`identify`'s statistics of 300 random transitions of the exact linear model on (alpha, alpha_dot,
    beta_dot), and that model's (Ad, bd)."""
    a, b = linearise(config.segway)
    kept = np.array([0, 2, 3])
    ad, bd = discretise(a[np.ix_(kept, kept)], b[kept], config.trial.sample_time)
    rng = np.random.default_rng(3)
    observations, acted = rng.uniform(-0.5, 0.5, (301, 3)), rng.uniform(-2, 2, 300)
    gram, cross = np.zeros((4, 4)), np.zeros((4, 3))
    for k in range(300):
        identify(gram, cross, np.vstack([observations[k], ad @ observations[k] + bd * acted[k]]), acted[k:k + 1])
    return gram, cross, ad, bd


def test_the_identified_gain_is_the_widened_lqrs() -> None:
    """Fitted on the transitions of the exact linear model, the integral's gain is the LQR's of that model with
    its state widened by the wheel rates' sum (weight 0.01 on the wheel's angle), and negative: a wheel that
    has rolled forward is driven back."""
    config = load_config(TrainAcConfig, LINK_WHEEL, INTEGRAL)
    plant = learner_settings(config).plant()
    assert identified_wheel_integral(np.zeros((4, 4)), np.zeros((4, 3)), plant, 0, 0.01) == 0.0  # nothing fitted yet
    gram, cross, ad, bd = identified_on_the_exact_model(config)
    widened_a, widened_b = np.zeros((4, 4)), np.concatenate([bd, [0.0]])
    widened_a[:3, :3], widened_a[3, 3], widened_a[3, 2] = ad, 1.0, 1.0
    q = np.diag([*config.reward.state_weights, 0.01 * 0.02 ** 2])
    expected = delayed_lqr(widened_a, widened_b, q, config.reward.input_weight, 0)[3]
    assert identified_wheel_integral(gram, cross, plant, 0, 0.01) == pytest.approx(expected, rel=1e-5)
    assert expected < 0


def test_the_integral_takes_away_the_drift_a_gyro_bias_leaves() -> None:
    """The exact LQR as the actor, a gyro bias of 0.01 rad/s on the link rate and the wheel rate by differencing
    its encoder (as on the realistic plant; nothing else imperfect), 60 s: without the integral the wheel
    settles rolling; with the gain identified from the exact model's transitions it comes to rest (a biased
    wheel-rate sensor would leave its own bias: the sum is of what the sensor reports)."""
    config = load_config(TrainAcConfig, LINK_WHEEL, INTEGRAL)
    gram, cross, _, _ = identified_on_the_exact_model(config)
    identified = identified_wheel_integral(gram, cross, learner_settings(config).plant(), 0, 0.01)
    drift = {}
    for gain in (0.0, identified):
        learner, config = learner_with(exact_gains(load_config(TrainAcConfig, LINK_WHEEL, [])), gain,
                                       ["plant.gyro_bias=0.01", "plant.rates=[\"sensor\", \"difference\"]"])
        env = env_for(config, config.plant, horizon=60.0)
        learner_policy = RbfPolicy(learner.settings.grid, learner.actor, learner.critic, tuple(config.observed), 5.0,
                                   learner.settings.encoder, {}, np.zeros(0), wheel_integral=gain)
        rates = [abs(np.mean(rollout(learner_policy, env, np.array(config.trial.start_state), seed=s).states[-50:, 3]))
                 for s in range(3)]
        drift[gain] = float(np.median(rates))
    assert drift[0.0] > 0.01 and drift[identified] < drift[0.0] / 10, drift


def test_the_integral_needs_the_wheel_rate() -> None:
    with pytest.raises(InputError, match="beta_dot must be observed"):
        load_config(TrainAcConfig, CONFIGS / "mbac-link-memory.toml", INTEGRAL)
