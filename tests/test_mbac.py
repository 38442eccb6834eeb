"""The 'mbac' learner: its least-squares model, imagined trials that never call the simulator,
resume and determinism through the CLI, and a short run that balances link + wheel."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, assert_input_error, in_process, run_dirs

from segctl.config import TrainAcConfig, load_config
from segctl.rl.kernel.actor_critic import ActorCritic, learner_observations
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.kernel.learned_model import (
    NO_BREAKS,
    LearnedModel,
    accumulate,
    decoder_weights,
    design_rows,
    filtered_inputs,
    last_changes,
    least_squares_weights,
    model_step,
    model_step_work,
    no_model,
    observed_variables,
    one_step_error,
    trial_rows,
)
from segctl.rl.learners.mbac import average_actor, model_grid, options
from segctl.rl.training import Trainer, learner_settings
from segctl.sae.encoder_kernel import EncoderArrays
from segctl.segway.dynamics import U_MAX_INDEX

LINK_WHEEL = CONFIGS / "mbac-link-wheel.toml"


def fit(observations, next_observations, inputs, periodic, grid, ridge, batches=1):
    m2 = 2 * (1 + observations.shape[1] + grid.size)
    gram, cross = np.zeros((m2, m2)), np.zeros((m2, observations.shape[1]))
    for part in np.array_split(np.arange(len(inputs)), batches):
        rows = np.empty((len(part), m2))
        targets = np.empty((len(part), observations.shape[1]))
        design_rows(observations[part], next_observations[part], inputs[part], np.zeros((len(part), 0)), periodic, grid.record(), rows, targets, NO_BREAKS)
        accumulate(gram, cross, rows, targets)
    return least_squares_weights(gram, cross, ridge)


def test_fit_equals_direct_least_squares_on_a_known_linear_system() -> None:
    rng = np.random.default_rng(3)
    a = np.array([[0.0, 0.02], [0.4, -0.01]])  # x' - x = A x + b u: inside the model's linear part
    b = np.array([0.001, -0.05])
    observations = rng.uniform(-1, 1, (500, 2))
    inputs = rng.uniform(-2, 2, 500)
    next_observations = observations + observations @ a.T + np.outer(inputs, b)
    grid = RbfGrid.build([-1.0, -1.0], [1.0, 1.0], [4, 4], [0.3, 0.3], [3, 3])
    periodic = np.array([False, False])

    weights = fit(observations, next_observations, inputs, periodic, grid, ridge=1e-10, batches=3)
    rows = np.empty((500, weights.shape[0] * 2))
    targets = np.empty((500, 2))
    design_rows(observations, next_observations, inputs, np.zeros((500, 0)), periodic, grid.record(), rows, targets, NO_BREAKS)
    np.testing.assert_allclose(targets, observations @ a.T + np.outer(inputs, b), atol=1e-15)
    direct, *_ = np.linalg.lstsq(rows, targets, rcond=None)  # the same problem, solved in one go
    m = weights.shape[0]
    np.testing.assert_allclose(rows[:, :m] @ weights[:, :, 0] + rows[:, m:] @ weights[:, :, 1], rows @ direct,
                               atol=1e-7)
    assert one_step_error(weights, rows, targets) < 1e-7  # the linear system is inside the model class
    # the statistics of three batches are those of one (the weights themselves are not unique: the
    # normalised RBFs sum to the constant, so only predictions are compared)
    single = fit(observations, next_observations, inputs, periodic, grid, 1e-10, batches=1)
    np.testing.assert_allclose(rows[:, :m] @ single[:, :, 0] + rows[:, m:] @ single[:, :, 1],
                               rows[:, :m] @ weights[:, :, 0] + rows[:, m:] @ weights[:, :, 1], atol=1e-7)
    with pytest.raises(ValueError, match="ridge must be positive"):
        least_squares_weights(np.eye(4), np.zeros((4, 1)), 0.0)


def test_input_breaks_hold_a_dead_zone_the_affine_input_term_cannot() -> None:
    """x' - x = A x + b (u - clip(u, -0.5, 0.5)): a linear plant behind a motor whose 0.5 moves nothing. The
    model with a break at 0.5 fits it exactly; without one it cannot, and a model step with the break
    predicts that a small input does nothing."""
    rng = np.random.default_rng(4)
    a, b, dead = np.array([[0.0, 0.02], [0.4, -0.01]]), np.array([0.001, -0.05]), 0.5
    observations, inputs = rng.uniform(-1, 1, (600, 2)), rng.uniform(-3, 3, 600)
    acted = inputs - np.clip(inputs, -dead, dead)
    next_observations = observations + observations @ a.T + np.outer(acted, b)
    grid = RbfGrid.build([-1.0, -1.0], [1.0, 1.0], [4, 4], [0.3, 0.3], [3, 3])
    periodic = np.array([False, False])
    errors = {}
    for breaks in (NO_BREAKS, np.array([dead]), np.array([0.25, dead, 1.0])):
        columns = 2 * (1 + 2 + grid.size) + len(breaks)
        rows, targets = np.empty((600, columns)), np.empty((600, 2))
        design_rows(observations, next_observations, inputs, np.zeros((600, 0)), periodic, grid.record(), rows,
                    targets, breaks)
        np.testing.assert_array_equal(rows[:, columns - len(breaks):], np.clip(inputs[:, None], -breaks, breaks))
        gram, cross = np.zeros((columns, columns)), np.zeros((columns, 2))
        accumulate(gram, cross, rows, targets)
        weights = least_squares_weights(gram, cross, 1e-10, len(breaks))
        assert weights.shape == (1 + 2 + grid.size + len(breaks), 2, 2)
        errors[len(breaks)] = one_step_error(weights, rows, targets)
        if len(breaks) == 1:
            model = LearnedModel(weights, grid.record(), np.full(2, -1e9), np.full(2, 1e9), np.zeros(0), np.zeros(0),
                                 np.zeros((0, 2)), breaks)
    assert errors[1] < 1e-7 and errors[3] < 1e-7  # the dead zone is inside the class, with other breaks too
    assert errors[0] > 1e-3  # the affine input term alone misses it by orders of magnitude more
    config = load_config(TrainAcConfig, LINK_WHEEL, ["observed=[\"alpha\", \"alpha_dot\"]", "features.counts=[4, 4]",
                                                      "features.ranges=[[-1.0, 1.0], [-1.0, 1.0]]", "features.widths=[0.3, 0.3]",
                                                      "reward.state_weights=[3.0, 0.1]"])
    plant = learner_settings(config).plant()
    x = np.array([0.3, 0.0, -0.2, 0.0])
    for u in (0.4, -0.4, 2.0):  # inside the dead zone nothing acts; outside, u - 0.5 does
        moved = x.copy()
        assert model_step(moved, u, plant, model, model.grid, model_step_work(plant, model))
        observed = x[[0, 2]]
        expected = observed + a @ observed + b * (u - np.clip(u, -dead, dead))
        np.testing.assert_allclose(moved[[0, 2]], expected, atol=1e-6)


def test_design_rows_wrap_the_angle() -> None:
    grid = RbfGrid.build([-np.pi], [np.pi], [3], [1.0], [3])
    rows, targets = np.empty((1, 2 * 5)), np.empty((1, 1))
    design_rows(np.array([[3.1]]), np.array([[-3.1]]), np.array([0.0]), np.zeros((1, 0)), np.array([True]), grid.record(), rows, targets, NO_BREAKS)
    assert targets[0, 0] == pytest.approx(2 * np.pi - 6.2)


def small_config(*sets: str) -> TrainAcConfig:
    return load_config(TrainAcConfig, LINK_WHEEL, ["learner.imagined_trials=3", *sets])


def fitted_model(config: TrainAcConfig, trial) -> LearnedModel:
    settings = learner_settings(config)
    grid = model_grid(config, settings.grid)
    observed = settings.observed_indices
    data = trial_rows(observed_variables(trial.states, observed), trial.inputs, observed == 0, grid, np.zeros(0))
    gram, cross = np.zeros((data.rows.shape[1],) * 2), np.zeros((data.rows.shape[1], data.targets.shape[1]))
    accumulate(gram, cross, data.rows, data.targets)
    low, high = data.observations.min(axis=0) - 1.0, data.observations.max(axis=0) + 1.0
    return LearnedModel(least_squares_weights(gram, cross, 1e-3), grid.record(), low, high, np.zeros(0), np.zeros(0),
                        np.zeros((0, 3)))


def test_imagined_trials_never_call_the_simulator() -> None:
    """With every physical parameter NaN, a real trial fails at its first step and an imagined one runs."""
    config = small_config()
    exploration = np.random.default_rng(0).normal(0, 1, 401)
    real = ActorCritic(learner_settings(config)).trial(np.array(config.trial.start_state), exploration, 0.5, True)
    model = fitted_model(config, real)._replace(low=np.full(3, -1e9), high=np.full(3, 1e9))  # never cut

    settings = learner_settings(config)
    broken = np.full_like(settings.segway, np.nan)
    broken[U_MAX_INDEX] = settings.segway[U_MAX_INDEX]
    no_plant = ActorCritic(dataclasses.replace(settings, segway=broken))
    assert no_plant.trial(np.array(config.trial.start_state), exploration, 0.5, True).failed_step == 1
    imagined = no_plant.imagined_trial(model, np.array(config.trial.start_state), exploration)
    assert imagined.failed_step == 0 and imagined.cut_step == 0 and np.isfinite(imagined.states).all()
    assert len(imagined.rewards) == 400
    assert np.abs(no_plant.critic).sum() > 0  # it learned from what it imagined


def test_an_imagined_trial_is_cut_where_the_model_leaves_its_data() -> None:
    config = small_config()
    learner = ActorCritic(learner_settings(config))
    real = learner.trial(np.array(config.trial.start_state), np.zeros(401), 0.5, True)
    model = fitted_model(config, real)._replace(low=np.array([-0.5, -50.0, -50.0]), high=np.array([0.5, 50.0, 50.0]))
    imagined = learner.imagined_trial(model, np.array(config.trial.start_state), np.full(401, 1.0))  # pushed over
    assert 0 < imagined.cut_step < 401
    assert len(imagined.rewards) == imagined.cut_step - 1 and len(imagined.states) == imagined.cut_step
    assert np.all(np.abs(imagined.states[:, 0]) <= 0.5)


def records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_mbac_resumes_bit_for_bit_and_repeats(runs_dir: Path) -> None:
    arguments = ["--config", LINK_WHEEL, "--set", "learner.imagined_trials=20", "--set", "checkpoint_every=2"]
    assert in_process(runs_dir, "train-ac", *arguments, "--set", "trials=2").returncode == 0
    (extended,) = run_dirs(runs_dir, "train-ac")
    result = in_process(runs_dir, "train-ac", "--resume", extended.name, "--set", "trials=4")
    assert result.returncode == 0, result.stderr
    assert in_process(runs_dir, "train-ac", *arguments, "--set", "trials=4").returncode == 0
    straight = next(p for p in run_dirs(runs_dir, "train-ac") if p != extended)
    timing = {"seconds", "imagined_seconds"}
    strip = lambda rs: [{k: v for k, v in r.items() if k not in timing} for r in rs]
    assert strip(records(extended)) == strip(records(straight))
    assert all(r["imagined_trials"] == 20 and r["imagined_steps"] > 0 for r in records(straight))
    assert "model_error" not in records(straight)[0] and records(straight)[1]["model_error"] > 0
    checkpoints = [np.load(p / "checkpoint.npz", allow_pickle=False) for p in (extended, straight)]
    for name in ("actor", "critic", "mbac_gram", "mbac_weights", "mbac_low", "mbac_high"):
        np.testing.assert_array_equal(checkpoints[0][name], checkpoints[1][name])
    assert int(checkpoints[1]["mbac_transitions"][0]) == 4 * 400  # every real transition, no imagined one

    assert in_process(runs_dir, "evaluate", straight.name, "--set", "random_starts=2").returncode == 0
    report = in_process(runs_dir, "report", straight.name)
    assert report.returncode == 0, report.stderr
    (page,) = run_dirs(runs_dir, "report")
    assert (page / "run0-imagination.png").stat().st_size > 10_000


@pytest.mark.learning
def test_mbac_balances_link_and_wheel_in_a_few_trials() -> None:
    config = load_config(TrainAcConfig, LINK_WHEEL, ["trials=4", "learner.imagined_trials=200"])
    trainer = Trainer(config, learner_settings(config))
    for _ in range(config.trials):
        trainer.next_trial()
    assert trainer.first_balanced_trial() is not None and trainer.first_balanced_trial() <= 4
    assert trainer.evaluations[-1][2] > -200  # the LQR's return on this task is -116


def test_mbac_refuses_bad_options(runs_dir: Path) -> None:
    result = in_process(runs_dir, "train-ac", "--config", LINK_WHEEL, "--set", "learner.ridge=0")
    assert_input_error(result, "learner.ridge: Input should be greater than 0")
    result = in_process(runs_dir, "train-ac", "--config", LINK_WHEEL, "--set", "learner.imagined=5")
    assert_input_error(result, "learner.imagined: Extra inputs are not permitted")
    result = in_process(runs_dir, "train-ac", "--config", LINK_WHEEL, "--set", "learner.actor_average=0.01",
                        "--set", "learner.imagined_trials=0")
    assert_input_error(result, "learner.actor_average averages the actor over imagined trials")
    result = in_process(runs_dir, "train-ac", "--config", LINK_WHEEL, "--set", "learner.input_breaks=[0.5, 0.25]")
    assert_input_error(result, "input_breaks must be positive and increasing, got [0.5, 0.25]")
    result = in_process(runs_dir, "train-ac", "--config", LINK_WHEEL, "--set", "learner.input_breaks=[0.5]",
                        "--set", 'learner.imagined_actor="lookahead"')
    assert_input_error(result, "learner.input_breaks is not in the lookahead actor's gradient")
    assert not run_dirs(runs_dir, "train-ac")


def test_the_average_actor_is_a_plain_mean_then_exponential() -> None:
    average, count = np.zeros(2), np.zeros(1)
    for actor in ([2.0, 4.0], [4.0, 0.0], [6.0, 6.0], [4.0, 2.0]):
        average_actor(average, np.array(actor), count, 0.25)
    np.testing.assert_allclose(average, [4.0, 3.0])  # the mean of the four (steps 1, 1/2, 1/3, 1/4)
    average_actor(average, np.array([8.0, 7.0]), count, 0.25)  # now 0.25, not 1/5
    np.testing.assert_allclose(average, [5.0, 4.0])
    assert count[0] == 5


def test_with_an_average_actor_the_policy_is_the_average(runs_dir: Path) -> None:
    """Greedy evaluations and policy.npz use the averaged actor; the learning actor goes on; resume keeps both."""
    arguments = ["--config", LINK_WHEEL, "--set", "learner.imagined_trials=10", "--set", "learner.actor_average=0.05",
                 "--set", "checkpoint_every=1"]
    assert in_process(runs_dir, "train-ac", *arguments, "--set", "trials=1").returncode == 0
    (extended,) = run_dirs(runs_dir, "train-ac")
    assert in_process(runs_dir, "train-ac", "--resume", extended.name, "--set", "trials=2").returncode == 0
    assert in_process(runs_dir, "train-ac", *arguments, "--set", "trials=2").returncode == 0
    straight = next(p for p in run_dirs(runs_dir, "train-ac") if p != extended)
    states = [np.load(p / "checkpoint.npz", allow_pickle=False) for p in (extended, straight)]
    for name in ("actor", "critic", "policy_actor", "mbac_averaged"):
        np.testing.assert_array_equal(states[0][name], states[1][name])
    state = states[1]
    assert state["mbac_averaged"][0] == 20  # one step per imagined trial
    assert not np.array_equal(state["policy_actor"], state["actor"])
    policy = np.load(straight / "policy.npz", allow_pickle=False)
    np.testing.assert_array_equal(policy["actor"], state["policy_actor"])

    settings = learner_settings(load_config(TrainAcConfig, LINK_WHEEL, arguments[3::2]))
    start = np.array(small_config().trial.start_state)
    greedy = ActorCritic(settings, state["critic"], state["policy_actor"]).greedy_trial(start)  # built from a policy
    assert records(straight)[-1]["greedy_return"] == greedy.total_reward
    assert ActorCritic(settings, state["critic"], state["actor"]).greedy_trial(start).total_reward != greedy.total_reward


def test_input_filters_let_the_model_see_what_the_inputs_drove() -> None:
    """x' - x = 0.3 w with an unobserved w+ = 0.9 w + 0.1 u: exact with the filter rho = 0.9, not without."""
    rng = np.random.default_rng(5)
    inputs = rng.uniform(-1, 1, 400)
    poles = np.array([0.9])
    hidden = filtered_inputs(inputs, poles)
    np.testing.assert_allclose(hidden[:4, 0], [0.0, 0.1 * inputs[0], 0.09 * inputs[0] + 0.1 * inputs[1],
                                               0.081 * inputs[0] + 0.09 * inputs[1] + 0.1 * inputs[2]])
    x = np.concatenate([[0.0], np.cumsum(0.3 * hidden[:-1, 0])])[:, None]
    grid = RbfGrid.build([-2.0], [2.0], [3], [1.0], [3])
    periodic = np.array([False])
    errors = []
    for h in (hidden[:-1], np.zeros((400, 0))):
        m2 = 2 * (2 + h.shape[1] + 3)
        rows, targets = np.empty((400, m2)), np.empty((400, 1))
        design_rows(x[:-1], x[1:], inputs, h, periodic, grid.record(), rows, targets, NO_BREAKS)
        gram, cross = np.zeros((m2, m2)), np.zeros((m2, 1))
        accumulate(gram, cross, rows, targets)
        errors.append(one_step_error(least_squares_weights(gram, cross, 1e-9), rows, targets))
    assert errors[0] < 1e-6 < 1e-3 < errors[1]


def test_mbac_gives_the_same_numbers_whatever_the_blas_threads(tmp_path: Path) -> None:
    """The least-squares fit runs on one BLAS thread: alone (every core) or in a sweep's worker (one
    thread), the same config and seed give the same numbers (OpenBLAS's threads change the solve's last bits)."""
    script = tmp_path / "run.py"
    script.write_text(
        "from pathlib import Path\n"
        "from segctl.config import TrainAcConfig, load_config\n"
        "from segctl.rl.training import Trainer, learner_settings\n"
        f"config = load_config(TrainAcConfig, Path({str(LINK_WHEEL)!r}), "
        "['trials=3', 'learner.imagined_trials=40'], seed=1000)\n"
        "trainer = Trainer(config, learner_settings(config))\n"
        "print([repr(trainer.next_trial()['greedy_return']) for _ in range(3)])\n")
    outputs = []
    for threads in ("1", "2"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads}
        done = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout)
    assert outputs[0] == outputs[1]


def test_the_decoder_is_the_least_squares_readout_of_the_reward_variables() -> None:
    """y = A c + b is inside the decoder's class: decoder_weights reproduces it from the model's Gram matrix."""
    rng = np.random.default_rng(7)
    codes = rng.uniform(-1, 1, (301, 2))
    y = codes @ np.array([[0.5, -2.0], [1.5, 0.25]]) + np.array([0.1, -0.3])
    grid = RbfGrid.build([-1.0, -1.0], [1.0, 1.0], [3, 3], [0.5, 0.5], [3, 3])
    data = trial_rows(codes, rng.uniform(-1, 1, 300), np.array([False, False]), grid, np.zeros(0))
    gram = np.zeros((data.rows.shape[1],) * 2)
    accumulate(gram, np.zeros((data.rows.shape[1], 2)), data.rows, data.targets)
    m = data.rows.shape[1] // 2
    decoder = decoder_weights(gram, data.rows[:, :m].T @ y[:-1], 1e-10)
    np.testing.assert_allclose(data.rows[:, :m] @ decoder, y[:-1], atol=1e-6)


def linear_code_learner(config: TrainAcConfig, segway: np.ndarray | None = None) -> ActorCritic:
    """A learner on the code (alpha, alpha_dot / 5, beta_dot / 5) of a one-layer linear encoder."""
    weights = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.2, 0.0], [0.0, 0.0, 0.0, 0.2]])
    encoder = EncoderArrays.from_layers([(weights, np.zeros(3))], "tanh", np.zeros(4), np.ones(4))
    grid = RbfGrid.build([-np.pi, -5.0, -5.0], [np.pi, 5.0, 5.0], [12, 12, 12], [0.1, 0.5, 0.5], [3, 3, 3])
    settings = learner_settings(config, encoder, grid)
    return ActorCritic(settings if segway is None else dataclasses.replace(settings, segway=segway))


def test_a_model_of_the_code_decodes_the_reward_and_never_calls_the_simulator() -> None:
    """model_space = 'code': the model carries the code, the reward is the task's of the decoded variables;
    with every physical parameter NaN the imagined trial still runs."""
    config = small_config()
    learner = linear_code_learner(config)
    real = learner.trial(np.array(config.trial.start_state), np.random.default_rng(0).normal(0, 1, 401), 0.5, True)
    codes = learner_observations(real.states, learner.settings)
    np.testing.assert_allclose(codes[:, 1:], real.states[:, 2:] / 5)  # the encoder, as the real trial saw it
    grid = model_grid(config, learner.settings.grid)
    data = trial_rows(codes, real.inputs, np.zeros(3, dtype=np.bool_), grid, np.zeros(0))
    gram, cross = np.zeros((data.rows.shape[1],) * 2), np.zeros((data.rows.shape[1], 3))
    accumulate(gram, cross, data.rows, data.targets)
    m = data.rows.shape[1] // 2
    observed = observed_variables(real.states, learner.settings.observed_indices)
    decoder = decoder_weights(gram, data.rows[:, :m].T @ observed[:-1], 1e-3)
    model = LearnedModel(least_squares_weights(gram, cross, 1e-3), grid.record(), np.full(3, -1e9), np.full(3, 1e9),
                         np.zeros(0), np.zeros(0), decoder)

    # one model step from each real state and its code, with the real input: the decoded velocities
    # track the plant (alpha, which wraps in this falling trial and jumps the code, is not asserted)
    plant, work = learner.settings.plant(), model_step_work(learner.settings.plant(), model)
    predicted = np.empty((400, 4))
    for k in range(400):
        work.observation[:] = codes[k]
        predicted[k] = real.states[k]
        model_step(predicted[k], real.inputs[k], plant, model, model.grid, work)
    error = np.sqrt(np.mean((predicted[:, 2:] - real.states[1:, 2:]) ** 2, axis=0))
    change = np.sqrt(np.mean(np.diff(real.states[:, 2:], axis=0) ** 2, axis=0))
    assert (error < 0.1 * change).all(), (error, change)

    broken = np.full_like(learner.settings.segway, np.nan)
    broken[U_MAX_INDEX] = learner.settings.segway[U_MAX_INDEX]
    no_plant = linear_code_learner(config, broken)
    imagined = no_plant.imagined_trial(model, np.array(config.trial.start_state), np.zeros(401))
    assert imagined.failed_step == 0 and len(imagined.rewards) == 400 and np.isfinite(imagined.states).all()
    # the reward of each imagined step is the task's reward of the decoded variables, which the
    # decoder reads from the code the model carries: alpha and the velocities are the code's, rescaled
    assert imagined.rewards[0] < 0 and not np.allclose(imagined.states[1:, 2], imagined.states[0, 2])
    with pytest.raises(ValueError, match="needs a learner on that code"):
        ActorCritic(learner_settings(config)).imagined_trial(model, np.array(config.trial.start_state), np.zeros(401))


def test_a_model_of_the_observed_variables_on_a_code_needs_their_ranges(runs_dir: Path) -> None:
    preset = CONFIGS / "drl-mbac.toml"
    config = load_config(TrainAcConfig, preset)
    assert options(config).model_space == "observed"
    result = in_process(runs_dir, "train-ac", "--config", preset, "--set", "learner.model_ranges=null")
    assert_input_error(result, "learner.model_ranges: Input should be a valid list (got 'null')")
    without = preset.read_text().replace("model_ranges =", "# model_ranges =")
    (runs_dir / "no-ranges.toml").write_text(without)
    result = in_process(runs_dir, "train-ac", "--config", runs_dir / "no-ranges.toml")
    assert_input_error(result, "learner.model_space = 'observed' on a code needs learner.model_ranges")
    result = in_process(runs_dir, "train-ac", "--config", preset, "--set", "learner.model_ranges=[[-1, 1]]")
    assert_input_error(result, "learner.model_ranges needs 3 [low, high] pairs")


def test_the_history_lets_the_model_see_the_last_change() -> None:
    """x_{k+1} - x_k = 0.5 (x_k - x_{k-1}) + 0.1 u_k (second order): exact with the history, not without."""
    rng = np.random.default_rng(11)
    inputs = rng.uniform(-1, 1, 400)
    x = np.zeros(401)
    for k in range(400):
        x[k + 1] = x[k] + 0.5 * (x[k] - (x[k - 1] if k > 0 else 0.0)) + 0.1 * inputs[k]
    observations = x[:, None]
    np.testing.assert_allclose(last_changes(observations, np.array([False]))[:3, 0], [0.0, x[1], x[2] - x[1]])
    grid = RbfGrid.build([-3.0], [3.0], [3], [1.0], [3])
    errors = []
    for history in (True, False):
        data = trial_rows(observations, inputs, np.array([False]), grid, np.zeros(0), history)
        gram, cross = np.zeros((data.rows.shape[1],) * 2), np.zeros((data.rows.shape[1], 1))
        accumulate(gram, cross, data.rows, data.targets)
        errors.append(one_step_error(least_squares_weights(gram, cross, 1e-9), data.rows, data.targets))
    assert errors[0] < 1e-6 < 1e-3 < errors[1]


def test_an_imagined_trial_follows_the_model_with_its_filters_and_history() -> None:
    """With no exploration the actor stays zero (u = 0): the imagined states are the model's own
    recursion x_{k+1} = x_k + W_0' psi(x_k, h_k), h = (input filters, last change), run here in Python."""
    config = small_config("learner.input_filters=[0.9]", "learner.history=true")
    settings = learner_settings(config)
    learner = ActorCritic(settings)
    real = learner.trial(np.array(config.trial.start_state), np.random.default_rng(2).normal(0, 1, 401), 0.5, True)
    grid = model_grid(config, settings.grid)
    observed, poles = settings.observed_indices, np.array([0.9])
    data = trial_rows(observed_variables(real.states, observed), real.inputs, observed == 0, grid, poles, True)
    assert data.hidden.shape == (401, 1 + 3)
    gram, cross = np.zeros((data.rows.shape[1],) * 2), np.zeros((data.rows.shape[1], 3))
    accumulate(gram, cross, data.rows, data.targets)
    weights = least_squares_weights(gram, cross, 1e-3)
    model = LearnedModel(weights, grid.record(), np.full(3, -1e9), np.full(3, 1e9), poles, np.zeros(4), np.zeros((0, 3)))
    fresh = ActorCritic(settings)
    start = np.array([-0.05, 0.0, 0.1, 0.0])
    imagined = fresh.imagined_trial(model, start, np.zeros(51))
    assert np.all(fresh.actor == 0.0) and np.all(imagined.inputs == 0.0)

    x, hidden = observed_variables(start[None], observed)[0], np.zeros(4)
    dense = RbfGrid.build(list(grid.lows), list(grid.highs), list(grid.counts), list(grid.widths), list(grid.active))
    for k in range(50):
        rows, targets = np.empty((1, data.rows.shape[1])), np.empty((1, 3))
        design_rows(x[None], x[None], np.zeros(1), hidden[None], observed == 0, dense.record(), rows, targets, NO_BREAKS)
        change = rows[0, : weights.shape[0]] @ weights[:, :, 0]
        hidden = np.array([0.9 * hidden[0], *change])  # the filter of u = 0, then the change just predicted
        x = x + change
        x[0] = (x[0] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(imagined.states[k + 1, observed], x, rtol=1e-12, atol=1e-12)


def test_a_model_delay_fits_the_input_that_acted_and_imagines_it_as_late() -> None:
    """learner.model_delay = 1 on a plant with a 20 ms (one-sample) input delay: the model is fitted to
    u_{k-1}, and an imagined trial with that delay is the same trial, one sample later, as one where each
    input is applied at once but shifted by hand."""
    from segctl.rl.learners.mbac import delayed_inputs

    np.testing.assert_array_equal(delayed_inputs(np.array([1.0, 2.0, 3.0]), 1), [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(delayed_inputs(np.array([1.0, 2.0, 3.0]), 0), [1.0, 2.0, 3.0])
    config = small_config()
    learner = ActorCritic(learner_settings(config))
    real = learner.trial(np.array(config.trial.start_state), np.random.default_rng(1).normal(0, 1, 401), 0.5, True)
    model = fitted_model(config, real)._replace(low=np.full(3, -1e9), high=np.full(3, 1e9))
    start, pushes = np.array(config.trial.start_state), np.random.default_rng(2).normal(0, 1, 401)
    # without learning and with a zero actor, u_0 = 0 and u_k = pushes[k]: the motor gets 0, 0, pushes[1], ...
    zero = np.zeros(learner.settings.grid.size)
    late = learner.imagined_trial(model, start, pushes, learn=False, actor=zero, delay=1)
    shifted = np.concatenate([[0.0, 0.0], pushes[1:-1]])  # the same inputs, one sample later, applied at once
    at_once = learner.imagined_trial(model, start, shifted, learn=False, actor=zero)
    np.testing.assert_array_equal(late.states, at_once.states)
    assert not np.array_equal(late.states, learner.imagined_trial(model, start, pushes, learn=False, actor=zero).states)


def test_the_real_trials_model_record_has_the_types_of_a_learned_one() -> None:
    """numba compiles run_trial once per argument type: the record a real trial passes (no_model) must type as
    a learned model without input breaks does (a read-only empty default once made every mbac preset compile
    run_trial twice)."""
    import numba

    opts = options(load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml"))
    learned_breaks = np.array(opts.input_breaks, dtype=np.float64)  # as mbac builds its model (no breaks here)
    assert numba.typeof(no_model(3).input_breaks) == numba.typeof(learned_breaks)
    default_breaks = LearnedModel(*no_model(3)[:-1])  # input_breaks left to its default
    assert numba.typeof(default_breaks) == numba.typeof(no_model(3)._replace(input_breaks=learned_breaks))
