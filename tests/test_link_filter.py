"""The link angle through a complementary filter (`link_angle_filter`, rl/kernel/link_filter.py): the equation the
policy reads, the same in the kernel's trials and in the policy file `segctl evaluate` runs, what it takes off
the sensor's noise, and the input it refuses."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from segctl.config import TrainAcConfig, load_config
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.kernel.link_filter import filtered_link_angles
from segctl.rl.learners.mbac.linear_start import centre_values
from segctl.rl.policies.policy import RbfPolicy, env_for, load_policy, rollout, save_policy
from segctl.rl.training import learner_settings
from segctl.segway.control import delayed_lqr, discretise, linearise

REALISTIC = CONFIGS / "mbac-link-wheel-realistic.toml"  # its kernels are warmed (segctl.warm) for CI


def filtered_angles(measured: np.ndarray, weight: float, sample_time: float) -> np.ndarray:
    """a_k = c (a_{k-1} + dt w_k) + (1 - c) alpha_k from the measured states, in numpy (a_0 = alpha_0)."""
    angles = np.empty(len(measured))
    angles[0] = measured[0, 0]
    for k in range(1, len(measured)):
        angles[k] = weight * (angles[k - 1] + sample_time * measured[k, 2]) + (1 - weight) * measured[k, 0]
    return angles


def balancing_learner(weight: float, more: tuple[str, ...] = ()) -> tuple[ActorCritic, TrainAcConfig]:
    """The realistic link + wheel preset's learner with the filter, its actor the exact model's LQR as centre values."""
    config = load_config(TrainAcConfig, REALISTIC, [f"link_angle_filter={weight}", *more])
    settings = learner_settings(config)
    learner = ActorCritic(settings)
    a, b = linearise(config.segway)
    order = np.array([0, 2, 3])  # the preset observes (alpha, alpha_dot, beta_dot)
    ad, bd = discretise(a[np.ix_(order, order)], b[order], config.trial.sample_time)
    gains = delayed_lqr(ad, bd, np.diag(config.reward.state_weights), config.reward.input_weight, 0)
    learner.actor[:] = centre_values(settings.grid, gains, config.segway.max_input, saturated=False)
    learner.arrays["policy_actor"][:] = learner.actor  # the preset's greedy policy is its own array
    return learner, config


def exported(learner: ActorCritic, config: TrainAcConfig) -> RbfPolicy:
    settings = learner.settings
    return RbfPolicy(settings.grid, learner.actor, learner.critic, tuple(config.observed), config.segway.max_input,
                     settings.encoder, {}, np.zeros(0), link_filter=learner.link_filter,
                     sample_time=config.trial.sample_time)


def test_the_policy_reads_the_filtered_angle_as_the_kernel_does(tmp_path) -> None:
    """On a realistic draw (its encoders without counts: a count's floor turns the two paths' last-digit rounding
    into a count's difference): the policy file's rollout and the kernel's greedy trial give the same inputs,
    and the angle the policy ends on is the equation's, from the measurements; without the filter the inputs
    differ."""
    exact_encoders = ("plant.encoder_counts=[0, 0]",)
    learner, config = balancing_learner(0.9, exact_encoders)
    save_policy(tmp_path / "policy.npz", exported(learner, config))
    policy = load_policy(tmp_path / "policy.npz")
    assert (policy.link_filter, policy.sample_time) == (0.9, 0.02)
    env = env_for(config, config.plant, horizon=8.0)
    start = np.array(config.trial.start_state)
    evaluated = rollout(policy, env, start, seed=7)
    trial = learner.greedy_trial(start, plant_draw=env.draw)
    np.testing.assert_allclose(evaluated.inputs, trial.inputs, atol=1e-9)
    assert policy.link_angle == pytest.approx(filtered_angles(trial.measured[:-1], 0.9, 0.02)[-1], abs=1e-12)
    refiltered = filtered_link_angles(trial.measured, 0.9, 0.02)  # mbac's model's angle (model_link_angle)
    np.testing.assert_allclose(refiltered[:, 0], filtered_angles(trial.measured, 0.9, 0.02), atol=1e-12)
    np.testing.assert_array_equal(refiltered[:, 1:], trial.measured[:, 1:])
    unfiltered = learner_settings(load_config(TrainAcConfig, REALISTIC, list(exact_encoders)))
    plain = ActorCritic(unfiltered, critic=learner.critic.copy(), actor=learner.actor.copy())
    plain.arrays["policy_actor"][:] = learner.actor
    assert np.abs(plain.greedy_trial(start, plant_draw=env.draw).inputs - trial.inputs).max() > 0.01


class AngleRecorder:
    """The policy file's policy, recording the filtered link angle it reads at each step."""

    def __init__(self, policy: RbfPolicy):
        self.policy, self.angles = policy, []

    def reset(self) -> None:
        self.policy.reset()
        self.angles = []

    def input(self, state: np.ndarray) -> float:
        u = self.policy.input(state)
        self.angles.append(self.policy.link_angle)
        return u


def test_the_filter_takes_most_of_the_sensors_noise_off_the_angle() -> None:
    """Balancing on realistic draws through `segctl evaluate`'s rollout: the angle the policy reads is within
    half the sensor's error of the true one, where the sensor's own is its 0.01 rad."""
    learner, config = balancing_learner(0.9)
    recorder = AngleRecorder(exported(learner, config))
    env = env_for(config, config.plant, horizon=8.0)
    raw, filtered = [], []
    for seed in range(3):
        trajectory = rollout(recorder, env, np.array(config.trial.start_state), seed=seed)  # type: ignore[arg-type]
        assert np.abs(trajectory.states[-100:, 0]).max() < 0.1  # it balanced
        true_angles = trajectory.states[:-1, 0]  # the state each command was read from
        filtered.append(np.array(recorder.angles) - true_angles)
        draw = learner.greedy_trial(np.array(config.trial.start_state), plant_draw=env.draw)
        raw.append(draw.measured[:, 0] - draw.states[:, 0])
    raw_error, filtered_error = np.sqrt(np.mean(np.square(raw))), np.sqrt(np.mean(np.square(filtered)))
    assert raw_error > 0.008  # the sensor's 0.01 rad, as the plant draws it
    assert filtered_error < 0.5 * raw_error


def test_bad_filters_are_refused(tmp_path) -> None:
    with pytest.raises(InputError, match="link_angle_filter filters the link angle the policy reads: alpha must be"):
        load_config(TrainAcConfig, CONFIGS / "ac-link.toml", ["link_angle_filter=0.9", 'observed=["alpha_dot"]'])
    with pytest.raises(InputError, match="link_angle_filter"):
        load_config(TrainAcConfig, REALISTIC, ["link_angle_filter=1.0"])
    with pytest.raises(ValueError, match=r"a link-angle filter's weight is in \[0, 1\), not 1.0"):
        filtered_link_angles(np.zeros((3, 4)), 1.0, 0.02)
    with pytest.raises(ValueError, match=r"reads states of 4 variables by row, not an array of shape \(3, 2\)"):
        filtered_link_angles(np.zeros((3, 2)), 0.9, 0.02)
    learner, config = balancing_learner(0.9)
    save_policy(tmp_path / "policy.npz", exported(learner, config))
    arrays = dict(np.load(tmp_path / "policy.npz"))
    arrays["link_filter"] = np.array([1.5, 0.02])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match=r"a link-angle filter's weight is in \[0, 1\), not 1.5"):
        load_policy(tmp_path / "bad.npz")
    arrays["link_filter"] = np.array(["0.9", "0.02"])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match=r"a link-angle filter is two numbers \(weight, sample time > 0\)"):
        load_policy(tmp_path / "bad.npz")
