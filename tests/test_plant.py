"""The realistic plant (segway/plant.py): each imperfection against a case computed by hand, the ideal
default bit for bit, the same draws from the same seed, and the Gymnasium env with a [plant]."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from pydantic import ValidationError

from segctl.config import TrainAcConfig, load_config, plant_file_overrides
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.training import Trainer, learner_settings, trial_plant
from segctl.segway.env import SegwayEnv
from segctl.segway.parameters import PARAMETER_ORDER, SegwayParameters
from segctl.segway.plant import (
    PlantConfig,
    applied_input,
    dead_zone_input,
    draw_parameters,
    draw_plant,
    ideal_draw,
    measure_into,
    quantised,
)

from conftest import CONFIGS

REALISTIC = CONFIGS / "plant-realistic.toml"


def test_an_encoder_reports_whole_counts() -> None:
    quantum = 2 * math.pi / 2048  # 0.0030680 rad a count
    assert quantised(0.001, quantum) == 0.0  # a third of a count: still count 0
    assert quantised(0.0031, quantum) == pytest.approx(quantum)  # just past one count
    assert quantised(-0.001, quantum) == pytest.approx(-quantum)  # the floor, as an incremental encoder counts
    assert quantised(0.3, 0.0) == 0.3  # no encoder: the exact angle


def test_a_rate_by_difference_is_the_quantised_angle_over_one_sample() -> None:
    quantum = np.array([0.0, 0.1])  # a coarse wheel encoder, 0.1 rad a count, to compute by hand
    difference = np.array([False, True])
    previous, out = np.zeros(2), np.empty(4)
    no_noise, bias = np.zeros((0, 4)), np.array([0.0, 0.0, 0.05, 0.0])
    measure_into(np.array([0.2, 0.25, 1.0, 3.0]), 0, no_noise, bias, quantum, difference, previous, 0.02, out)
    assert out.tolist() == pytest.approx([0.2, 0.2, 1.05, 0.0])  # beta 2 counts; the first difference reads rest
    measure_into(np.array([0.21, 0.31, 1.0, 3.0]), 1, no_noise, bias, quantum, difference, previous, 0.02, out)
    # beta now 3 counts: (0.3 - 0.2) / 0.02 = 5 rad/s; alpha_dot from its gyro with the bias
    assert out.tolist() == pytest.approx([0.21, 0.3, 1.05, 5.0])


def test_noise_is_added_to_each_signal_of_its_sample() -> None:
    noise = np.array([[0.0, 0.0, 0.0, 0.0], [0.01, -0.02, 0.03, -0.04]])
    out = np.empty(4)
    measure_into(np.array([0.1, 0.2, 0.3, 0.4]), 1, noise, np.zeros(4), np.zeros(2), np.zeros(2, dtype=np.bool_),
                 np.zeros(2), 0.02, out)
    assert out.tolist() == pytest.approx([0.11, 0.18, 0.33, 0.36])


def test_a_delayed_input_reaches_the_motor_samples_later() -> None:
    line = np.zeros(2)  # two samples of delay; the motor is at rest before the first command
    commands = [1.0, 2.0, -3.0, 0.5, 7.0]
    applied = [applied_input(u, k, line, 0.0, 5.0) for k, u in enumerate(commands)]
    assert applied == [0.0, 0.0, 1.0, 2.0, -3.0]


def test_the_dead_zone_takes_its_band_off_the_saturated_input() -> None:
    assert dead_zone_input(0.05, 0.1, 5.0) == 0.0
    assert dead_zone_input(-0.09, 0.1, 5.0) == 0.0
    assert dead_zone_input(1.0, 0.1, 5.0) == pytest.approx(0.9)
    assert dead_zone_input(-2.0, 0.1, 5.0) == pytest.approx(-1.9)
    assert dead_zone_input(9.0, 0.1, 5.0) == pytest.approx(4.9)  # saturated first
    # 0.5 V of the 25 V at full input u_max = 5 is a band of 0.1 in input units
    draw = draw_plant(SegwayParameters(), PlantConfig(dead_zone=0.5), 0.02, 10, np.random.default_rng(0))
    assert draw.dead_band == pytest.approx(0.1)


def test_parameters_are_drawn_within_their_spread_from_the_seed() -> None:
    base = SegwayParameters()
    plant = PlantConfig(parameter_spread=0.3)
    draws = np.array([draw_parameters(base, plant, np.random.default_rng(seed)) for seed in range(200)])
    ratios = draws / base.as_array()
    fixed = [PARAMETER_ORDER.index(name) for name in ("gravity", "max_input")]
    spread = [i for i in range(len(PARAMETER_ORDER)) if i not in fixed]
    assert np.all(ratios[:, fixed] == 1.0)
    assert ratios[:, spread].min() >= 0.7 and ratios[:, spread].max() <= 1.3
    assert ratios[:, spread].min() < 0.72 and ratios[:, spread].max() > 1.28  # the whole range is used
    again = draw_parameters(base, plant, np.random.default_rng(7))
    assert np.array_equal(again, draws[7])
    only_mass = PlantConfig(parameter_spread=0.3, spread_parameters=["link_mass"])
    one = draw_parameters(base, only_mass, np.random.default_rng(3)) / base.as_array()
    assert [i for i in range(len(one)) if one[i] != 1.0] == [PARAMETER_ORDER.index("link_mass")]


def test_a_plant_config_refuses_what_no_plant_has() -> None:
    with pytest.raises(ValidationError, match="unknown parameters"):
        PlantConfig(spread_parameters=["link_colour"])
    with pytest.raises(ValidationError):
        PlantConfig(noise_std=[0.01, -0.01, 0.0, 0.0])
    with pytest.raises(ValidationError):
        PlantConfig(parameter_spread=1.0)  # a parameter drawn to zero


def test_the_ideal_plant_is_bit_for_bit_the_plant_without_a_draw() -> None:
    config = load_config(TrainAcConfig, CONFIGS / "ac-link.toml", ["trials=3"])
    learner = ActorCritic(learner_settings(config))
    start, exploration = np.array(config.trial.start_state), np.random.default_rng(0).normal(0, 0.5, 401)
    plain = learner.trial(start, exploration, 0.3, learn=False)
    drawn = learner.trial(start, exploration, 0.3, learn=False, plant_draw=ideal_draw(config.segway.as_array()))
    assert np.array_equal(plain.states, drawn.states) and np.array_equal(plain.rewards, drawn.rewards)
    assert plain.measured is None and np.array_equal(plain.sensed, plain.states)
    assert trial_plant(config, "trial", 1, 400) is None  # the ideal plant draws nothing


def test_a_learning_trial_sees_and_is_rewarded_on_what_its_sensors_report() -> None:
    overrides = ["trials=2"] + plant_file_overrides(REALISTIC)
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml", overrides)
    draw = trial_plant(config, "trial", 1, 400)
    again = trial_plant(config, "trial", 1, 400)
    assert np.array_equal(draw.noise, again.noise) and np.array_equal(draw.segway, again.segway)
    assert not np.array_equal(draw.segway, trial_plant(config, "trial", 2, 400).segway)  # a new plant each trial
    learner = ActorCritic(learner_settings(config))
    result = learner.trial(np.array(config.trial.start_state), np.zeros(401), 1.0, learn=False, plant_draw=draw)
    measured = result.measured
    assert measured is not None and not np.array_equal(measured, result.states)
    quantum = 2 * math.pi / 2048
    beta_counts = (measured[:, 1] - draw.noise[:, 1]) / quantum
    assert np.allclose(beta_counts, np.round(beta_counts), atol=1e-6)  # whole counts under the noise
    # the reward is the learner's, on the measured link + wheel-rate variables
    q, p = np.diag([3.0, 0.1, 0.1]), config.reward.input_weight
    seen = measured[1:][:, [0, 2, 3]]
    seen[:, 0] = (seen[:, 0] + np.pi) % (2 * np.pi) - np.pi
    expected = -np.einsum("ij,jk,ik->i", seen, q, seen) - p * result.inputs ** 2
    assert np.allclose(result.rewards, expected)
    # the command of step k reaches the motor one sample (20 ms) later
    assert draw.delay == 1


def test_a_short_run_on_the_realistic_plant_resumes_to_the_same_numbers() -> None:
    overrides = ["trials=2", "eval_every=1", "learner.imagined_trials=20"] + plant_file_overrides(REALISTIC)
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml", overrides)
    whole = Trainer(config, learner_settings(config))
    records = [whole.next_trial() for _ in range(2)]
    first = Trainer(config, learner_settings(config))
    first.next_trial()
    resumed = Trainer(config, learner_settings(config))
    resumed.restore(first.state())
    assert resumed.next_trial()["return"] == records[1]["return"]


def test_the_plant_file_becomes_overrides_and_a_file_without_one_is_refused(tmp_path) -> None:
    overrides = plant_file_overrides(REALISTIC)
    assert "plant.input_delay=0.02" in overrides
    plain = tmp_path / "no-plant.toml"
    plain.write_text("trials = 3\n")
    with pytest.raises(InputError, match="has no \\[plant\\] table"):
        plant_file_overrides(plain)


def test_the_env_with_a_plant_passes_check_env_and_draws_from_its_seed() -> None:
    from gymnasium.utils.env_checker import check_env

    plant = PlantConfig.model_validate(dict(load_config(TrainAcConfig, None, plant_file_overrides(REALISTIC)).plant))
    env = SegwayEnv(plant=plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env)
    first, _ = env.reset(seed=5)
    segway = env.draw.segway.copy()
    observations = [env.step(np.array([0.2]))[0] for _ in range(3)]
    again, _ = env.reset(seed=5)
    assert np.array_equal(first, again) and np.array_equal(env.draw.segway, segway)
    assert np.array_equal(observations[2], [env.step(np.array([0.2]))[0] for _ in range(3)][2])
    _, reward, _, _, info = env.step(np.array([0.0]))
    assert info["true_reward"] != reward  # the env rewards what is measured; the truth is in info
    ideal = SegwayEnv()
    observation, _ = ideal.reset(seed=5)
    assert np.array_equal(observation, ideal.state[[0, 2, 3]])


def test_collect_on_an_imperfect_plant_measures_through_its_encoders(runs_dir) -> None:
    from conftest import in_process, run_dirs
    import h5py

    base = ["--set", "duration=2", "--set", "sample_time=0.002"]
    ideal = in_process(runs_dir, "collect", *base)
    real = in_process(runs_dir, "collect", *base, "--plant", REALISTIC)
    assert ideal.returncode == 0 and real.returncode == 0, real.stderr
    plain, drawn = run_dirs(runs_dir, "collect")
    config = __import__("json").loads((drawn / "config.json").read_text())
    assert config["plant"]["encoder_counts"] == [2048, 2048]
    with h5py.File(plain / "data.h5") as a, h5py.File(drawn / "data.h5") as b:
        assert a["state"].shape == b["state"].shape
        assert not np.array_equal(a["state"][()], b["state"][()])  # another segway, another loop
        assert np.abs(b["state"][:, 0]).max() < 0.5  # the observer-based LQR still holds it


@pytest.mark.learning
def test_mbac_balances_link_and_wheel_on_the_realistic_plant_in_a_few_trials() -> None:
    """mbac-link-wheel-realistic.toml's learner (its linear start off, for speed), every real trial on its
    own draw of plant-realistic.toml's noise, bias, counts, differenced wheel rate, 20 ms delay, dead zone
    and spread, and its input breaks: balanced within six real trials and held from there to the end (seeds
    0 and 1 balanced from trial 2 and 3 under x86-64-v3 and x86-64-v2 alike; the hold-out seeds, with the
    linear start, by trial 3 on the median)."""
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-realistic.toml", [
        "trials=6", "learner.linear_start=false", "learner.linear_upright=0", "learner.linear_horizon=0",
        "learner.linear_after_hold=true", 'learner.linear_test="learning"', 'learner.linear_centres="saturated"'])
    assert config.plant.input_delay > 0 and "difference" in config.plant.rates  # the realistic plant itself
    trainer = Trainer(config, learner_settings(config))
    records = [trainer.next_trial() for _ in range(config.trials)]
    balanced = [r["trial"] for r in records if r.get("greedy_balanced")]
    assert balanced, [r.get("greedy_return") for r in records]
    assert balanced[0] <= 6 and balanced[-1] == config.trials

