"""mbac's dead-zone inverse (`learner.compensate_dead_zone`): the command it makes, the band its model implies,
the trials that command through it, and the policy file that carries it to `segctl evaluate`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIGS

from segctl.config import TrainAcConfig, load_config
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.kernel.input_compensation import NO_COMPENSATION, check_compensation, compensated_input
from segctl.rl.kernel.learned_model import LearnedModel, accumulate, design_rows, least_squares_weights
from segctl.rl.learners.mbac.dead_zone import (
    add_to_profile,
    add_trial_to_profile,
    dead_zone_output,
    implied_dead_zone,
    profile_bands,
    profiled_dead_zone,
    statistics_shapes,
    trial_profiled_dead_zone,
)
from segctl.rl.policies.policy import ObserverLqrPolicy, RbfPolicy, env_for, load_policy, save_policy
from segctl.rl.training import Trainer, check_extra_state, extra_state_shapes, learner_settings
from segctl.segway.plant import dead_zone_input

LINK_WHEEL = CONFIGS / "mbac-link-wheel.toml"
TWO_D = ["observed=[\"alpha\", \"alpha_dot\"]", "features.counts=[4, 4]", "features.ranges=[[-1.0, 1.0], [-1.0, 1.0]]",
         "features.widths=[0.3, 0.3]", "reward.state_weights=[3.0, 0.1]"]


def test_the_command_adds_the_band_back_smoothly_and_saturates() -> None:
    compensation = np.array([0.5, 0.3])
    for u in (-4.0, -1.0, -0.1, 0.0, 0.05, 0.7, 3.0):
        assert compensated_input(u, compensation, 5.0) == pytest.approx(min(max(u + 0.5 * math.tanh(u / 0.3), -5), 5))
    assert compensated_input(4.8, compensation, 5.0) == 5.0  # still within the motor's limit
    # away from zero the motor behind a 0.5 dead zone then gets what was asked for
    assert dead_zone_input(compensated_input(2.0, compensation, 5.0), 0.5, 5.0) == pytest.approx(2.0, abs=1e-5)
    assert compensated_input(0.3, NO_COMPENSATION, 5.0) == 0.3  # no band: u itself
    with pytest.raises(ValueError, match="band >= 0 and, with a band, width > 0"):
        check_compensation(np.array([0.5, 0.0]))
    check_compensation(NO_COMPENSATION)  # none: accepted
    with pytest.raises(ValueError, match="two finite numbers"):
        check_compensation(np.array([0.5, np.nan]))


def fitted_model(dead: float, breaks: np.ndarray) -> tuple[LearnedModel, object]:
    """The least-squares model, with `breaks`, of x' - x = A x + b (u - clip(u, -dead, dead)), and its plant."""
    rng = np.random.default_rng(4)
    a, b = np.array([[0.0, 0.02], [0.4, -0.01]]), np.array([0.001, -0.05])
    observations, inputs = rng.uniform(-1, 1, (800, 2)), rng.uniform(-5, 5, 800)
    next_observations = observations + observations @ a.T + np.outer(inputs - np.clip(inputs, -dead, dead), b)
    grid = RbfGrid.build([-1.0, -1.0], [1.0, 1.0], [4, 4], [0.3, 0.3], [3, 3])
    columns = 2 * (1 + 2 + grid.size) + len(breaks)
    rows, targets = np.empty((800, columns)), np.empty((800, 2))
    design_rows(observations, next_observations, inputs, np.zeros((800, 0)), np.array([False, False]), grid.record(),
                rows, targets, breaks)
    gram, cross = np.zeros((columns, columns)), np.zeros((columns, 2))
    accumulate(gram, cross, rows, targets)
    weights = least_squares_weights(gram, cross, 1e-10, len(breaks))
    model = LearnedModel(weights, grid.record(), np.full(2, -1e9), np.full(2, 1e9), np.zeros(0), np.zeros(0),
                         np.zeros((0, 2)), breaks)
    return model, learner_settings(load_config(TrainAcConfig, LINK_WHEEL, TWO_D)).plant()


@pytest.mark.parametrize("dead", [0.0, 0.3, 0.5, 0.8])
def test_the_model_implies_the_plants_dead_zone(dead: float) -> None:
    """Fitted on a linear plant behind a dead zone it is not told of, with the breaks mbac's realistic preset
    uses, the model implies that dead zone (none where there is none)."""
    model, plant = fitted_model(dead, np.array([0.25, 0.5, 1.0, 2.0]))
    assert implied_dead_zone(model, plant) == pytest.approx(dead, abs=0.02)


def test_no_breaks_imply_nothing() -> None:
    model, plant = fitted_model(0.5, np.zeros(0))
    assert implied_dead_zone(model, plant) == 0.0


def test_a_trial_commands_through_the_inverse_and_the_motor_gets_the_policys_input() -> None:
    """A real trial with a compensation records the commands (what the model is fitted to), and on a plant
    whose dead zone the band matches, the motor then acts as the policy's input asked away from zero."""
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-realistic.toml",
                         ["learner.compensate_dead_zone=true"])
    settings = learner_settings(config)
    learner = ActorCritic(settings)
    learner.actor[:] = np.random.default_rng(0).normal(0.0, 3.0, settings.grid.size)
    exploration = np.zeros(settings.steps + 1)
    plain = learner.trial(np.array(config.trial.start_state), exploration, None, learn=False)
    learner.arrays["input_compensation"][:] = (0.5, 0.3)
    compensated = learner.trial(np.array(config.trial.start_state), exploration, None, learn=False)
    first = compensated.inputs[0]  # the same first state, so the same policy input, commanded through the inverse
    assert first == pytest.approx(compensated_input(plain.inputs[0], np.array([0.5, 0.3]), 5.0))
    assert abs(first) > abs(plain.inputs[0])
    assert not np.allclose(plain.states, compensated.states)


def test_the_policy_file_carries_the_compensation(tmp_path) -> None:
    config = load_config(TrainAcConfig, LINK_WHEEL, TWO_D)
    settings = learner_settings(config)
    actor = np.linspace(-2.0, 2.0, settings.grid.size)
    policy = RbfPolicy(settings.grid, actor, np.zeros(settings.grid.size), tuple(config.observed), 5.0,
                       settings.encoder, {}, np.zeros(0), np.array([0.4, 0.2]))
    save_policy(tmp_path / "policy.npz", policy)
    loaded = load_policy(tmp_path / "policy.npz")
    np.testing.assert_array_equal(loaded.input_compensation, [0.4, 0.2])
    state = np.array([0.05, 0.0, 0.1, 0.0])
    u = loaded.input_for(loaded.observation(state))
    assert loaded.input(state) == pytest.approx(compensated_input(u, np.array([0.4, 0.2]), 5.0))
    assert loaded.input(state) != pytest.approx(u)
    arrays = dict(np.load(tmp_path / "policy.npz"))
    arrays["input_compensation"] = np.array([-0.4, 0.2])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match="is not a usable policy: an input compensation needs band >= 0"):
        load_policy(tmp_path / "bad.npz")


def test_compensation_needs_the_input_breaks() -> None:
    with pytest.raises(InputError, match="set learner.input_breaks"):
        load_config(TrainAcConfig, LINK_WHEEL, ["learner.compensate_dead_zone=true"])


def test_a_checkpoints_compensation_is_checked_before_a_trial_reads_it() -> None:
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-realistic.toml", ["learner.compensate_dead_zone=true"])
    state = {name: np.zeros(shape, dtype=np.int64 if name == "replay_counters" else np.float64)
             for name, shape in extra_state_shapes(config).items()}
    state["input_compensation"][:] = (0.1, 0.02)
    check_extra_state(state, config)  # a band and its width: accepted
    state["input_compensation"][:] = (0.1, 0.0)
    with pytest.raises(ValueError, match="with a band, width > 0"):
        check_extra_state(state, config)


def empty_statistics(estimate: str) -> dict[str, np.ndarray]:
    """A profiled estimate's statistics before any trial, for three observed variables."""
    return {name: np.zeros(shape) for name, shape in statistics_shapes(estimate, 3).items()}


def profiled_band(dead_zone_volts: float, parameter_spread: float, trials: int = 4) -> tuple[float, float]:
    """The bands `dead_zone_estimate = "profile"` and `"trial-profile"` read off `trials` trials of the
    observer LQR (with a little exploration) on the realistic plant, its dead zone and parameter spread set
    as given."""
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-realistic.toml",
                         [f"plant.dead_zone={dead_zone_volts}", f"plant.parameter_spread={parameter_spread}"])
    env, rng = env_for(config, config.plant), np.random.default_rng(0)
    store = empty_statistics("profile")
    own = empty_statistics("trial-profile")
    policy = ObserverLqrPolicy.design(config, config.plant)
    for trial in range(trials):
        policy.reset()
        env.reset(seed=trial, options={"state": np.array(config.trial.start_state)})
        observations, commands = [env.measured[[0, 2, 3]].copy()], []
        for _ in range(400):
            commands.append(float(np.clip(policy.input(env.measured) + 0.3 * rng.standard_normal(), -5, 5)))
            env.step(np.array([commands[-1] / 5]))
            observations.append(env.measured[[0, 2, 3]].copy())
        seen = np.array(observations)
        seen[:, 0] = np.arctan2(np.sin(seen[:, 0]), np.cos(seen[:, 0]))
        acted = np.concatenate([[0.0], commands[:-1]])  # the 20 ms delay: one sample
        add_to_profile(store, seen, acted, 5.0)
        add_trial_to_profile(own, seen, acted, 5.0)
    return profiled_dead_zone(store, 5.0), trial_profiled_dead_zone(own, 5.0)


@pytest.mark.parametrize("volts, spread", [(0.0, 0.0), (0.5, 0.0), (1.5, 0.0), (0.5, 0.1), (1.5, 0.1)])
def test_the_profile_finds_the_realistic_plants_dead_zone(volts: float, spread: float) -> None:
    """Noise, counts, the differenced wheel rate and the delay: the band whose linear model fits best is the
    motor's dead zone (volts / 25 V of u_max = 5), to one candidate's step (0.01); with +-10 % parameters (the
    motor's gain among them, so the band in the input's units moves per trial) within 10 %."""
    tolerance = {"rel": 0.1, "abs": 0.011} if spread else {"abs": 0.011}
    pooled, own = profiled_band(volts, spread)
    assert pooled == pytest.approx(volts / 5.0, **tolerance)
    assert own == pytest.approx(volts / 5.0, **tolerance)


def linear_trial(rng: np.random.Generator, input_gain: float, input_mean: float, input_std: float,
                 band: float) -> tuple[np.ndarray, np.ndarray]:
    """400 transitions of a stable 3-variable linear plant (alpha first, near the upright) behind a dead zone
    of `band`, its input gain as given, driven by Gaussian commands: (observations, commands)."""
    dynamics = np.array([[0.9, 0.02, 0.0], [0.0, 0.95, 0.0], [0.0, 0.01, 0.97]])
    input_column = input_gain * np.array([0.002, -0.05, 0.03])
    commands = input_mean + input_std * rng.standard_normal(400)
    observations = np.zeros((401, 3))
    for k, moved in enumerate(dead_zone_output(commands, band)):
        observations[k + 1] = dynamics @ observations[k] + input_column * moved + 1e-4 * rng.standard_normal(3)
    return observations, commands


def test_each_trials_own_model_reads_the_band_where_one_pooled_model_cannot() -> None:
    """Two trials of one dead zone on draws whose input gains differ by 30 %, one near rest and one holding a
    steady input (as a learner's trial does when its wheel rolls away): one linear model of both misfits the
    gain, and the misfit leaks into the band; each trial's own model reads it to the candidate."""
    rng = np.random.default_rng(0)
    pooled = empty_statistics("profile")
    own = empty_statistics("trial-profile")
    for input_gain, input_mean, input_std in ((1.0, 0.0, 0.7), (1.3, -2.0, 1.0)):
        observations, commands = linear_trial(rng, input_gain, input_mean, input_std, band=0.1)
        add_to_profile(pooled, observations, commands, 5.0)
        add_trial_to_profile(own, observations, commands, 5.0)
    assert trial_profiled_dead_zone(own, 5.0) == pytest.approx(0.1, abs=1e-12)
    assert abs(profiled_dead_zone(pooled, 5.0) - 0.1) > 0.05


def test_the_profile_waits_for_data() -> None:
    store = empty_statistics("profile")
    assert profiled_dead_zone(store, 5.0) == 0.0
    own = empty_statistics("trial-profile")
    observations, commands = linear_trial(np.random.default_rng(0), 1.0, 0.0, 0.7, band=0.1)
    add_trial_to_profile(own, observations[:21], commands[:20], 5.0)  # 20 transitions, 9 regressors: too few
    assert trial_profiled_dead_zone(own, 5.0) == 0.0
    add_trial_to_profile(own, observations, commands, 5.0)
    assert trial_profiled_dead_zone(own, 5.0) == pytest.approx(0.1, abs=1e-12)
    assert len(profile_bands(5.0)) == 51 and profile_bands(5.0)[-1] == pytest.approx(0.5)


@pytest.mark.parametrize("estimate", ["profile", "trial-profile"])
def test_the_profile_needs_no_breaks_but_the_upright_first(estimate: str) -> None:
    profile = ["learner.compensate_dead_zone=true", f"learner.dead_zone_estimate=\"{estimate}\""]
    load_config(TrainAcConfig, LINK_WHEEL, profile)  # no input breaks: accepted
    with pytest.raises(InputError, match=f"'{estimate}' fits the observed transitions near the upright: alpha must "
                                         "be the first observed variable"):
        load_config(TrainAcConfig, LINK_WHEEL, [*profile, "observed=[\"alpha_dot\", \"alpha\", \"beta_dot\"]"])
    with pytest.raises(InputError, match="dead_zone_estimate is for compensate_dead_zone"):
        load_config(TrainAcConfig, LINK_WHEEL, [f"learner.dead_zone_estimate=\"{estimate}\""])


def test_the_margin_scales_the_band_the_learner_reads() -> None:
    """compensation_margin k: after a real trial the inverse's band is k times the band read (the reading, off
    the commands the motor got in a trial that started without an inverse, is the same); a margin without
    compensate_dead_zone is refused."""
    bands = {}
    for margin in (1.0, 1.5):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-realistic-integral.toml",
                             ["trials=1", "learner.imagined_trials=2", f"learner.compensation_margin={margin}"])
        trainer = Trainer(config, learner_settings(config))
        trainer.next_trial()
        bands[margin] = float(trainer.learner.arrays["input_compensation"][0])
    assert bands[1.0] > 0.05
    assert bands[1.5] == pytest.approx(1.5 * bands[1.0], rel=1e-12)
    with pytest.raises(InputError, match="compensation_margin scales compensate_dead_zone's band"):
        load_config(TrainAcConfig, LINK_WHEEL, ["learner.compensation_margin=1.25"])
