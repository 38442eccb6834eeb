"""mbac's `linear_start` (rl/learners/mbac/linear_start.py): the compiled rollout of a linear feedback in the learned
model, the design that searches it, the actor's centre values, the model of the upright region, and a
run that resumes bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, assert_input_error, in_process

from segctl.config import TrainAcConfig, load_config
from segctl.rl.kernel.features import RbfGrid
from segctl.rl.kernel.learned_model import LearnedModel
from segctl.rl.learners.mbac import check_on_code, options
from segctl.rl.learners.mbac.linear import design_plant, upright_model
from segctl.rl.learners.mbac.linear_start import (
    centre_values,
    design_cost,
    held_upright,
    identified_lqr,
    identified_model,
    identify,
    kinematic_wheel_angle,
    linear_design,
    linear_feedback_cost,
)
from segctl.rl.policies.policy import lqr_baseline
from segctl.rl.training import Trainer, learner_settings
from segctl.segway.angles import wrap_angle
from segctl.segway.control import discrete_lqr, discretise, linearise

LINK_MEMORY = CONFIGS / "mbac-link-memory.toml"
FULL_LINEAR = CONFIGS / "mbac-full-linear.toml"
# y+ = A y + b u on (alpha, alpha_dot): an unstable link sampled at 0.02 s, pushed back by u
A = np.array([[1.0, 0.02], [0.5, 1.0]])
B = np.array([0.0, -0.1])


def linear_model(low: float = -1e9, high: float = 1e9) -> LearnedModel:
    """A learned model whose linear part is A, b and whose RBF part is zero: y+ = A y + b u."""
    grid = RbfGrid.build([-1.0, -1.0], [1.0, 1.0], [3, 3], [0.5, 0.5], [3, 3])
    weights = np.zeros((1 + 2 + grid.size, 2, 2))
    weights[1:3, :, 0] = (A - np.eye(2)).T  # psi = (1, y, RBFs): W_0[1 + j, o] = (A - I)[o, j]
    weights[0, :, 1] = B  # the input's constant term
    return LearnedModel(weights, grid.record(), np.full(2, low), np.full(2, high), np.zeros(0), np.zeros(0),
                        np.zeros((0, 2)))


def plant():
    return learner_settings(load_config(TrainAcConfig, LINK_MEMORY, [])).plant()


def direct_cost(gains: np.ndarray, start: np.ndarray, record) -> float:
    """The same rollout in plain numpy: y, the memory h (rho = 0.9), the saturated linear feedback."""
    y = np.array([wrap_angle(start[0]), start[2]])
    h = 0.0
    q = record.state_weights
    cost = 0.0
    for _ in range(record.steps):
        u = float(np.clip(-(gains[0] * y[0] + gains[1] * y[1] + gains[2] * h), -record.u_max, record.u_max))
        h = 0.9 * h + 0.1 * u
        change = [u * B[o] + y[0] * (A - np.eye(2))[o, 0] + y[1] * (A - np.eye(2))[o, 1] for o in range(2)]
        y = np.array([wrap_angle(y[0] + change[0]), y[1] + change[1]])  # the model's sum, term by term
        cost += y @ q @ y + record.input_weight * u * u
    return cost


def test_the_compiled_rollout_is_the_direct_one_in_a_known_linear_model() -> None:
    record = plant()
    assert list(record.memory_poles) == [0.9]
    start = np.array([-0.3, 0.0, 0.1, 0.0])
    for gains in (np.array([-8.0, -2.0, 0.5]), np.array([-12.0, -3.0, -1.0])):
        expected = direct_cost(gains, start, record)
        assert linear_feedback_cost(gains, start, record, linear_model(), np.zeros(401)) == pytest.approx(expected, rel=1e-12)
    # where the rollout leaves the trust box, each step it did not run costs 1,000
    falling = linear_feedback_cost(np.zeros(3), start, record, linear_model(-0.5, 0.5), np.zeros(401))
    assert 1e3 < falling < 1e3 * record.steps


def test_a_model_delay_reaches_the_model_a_sample_late() -> None:
    """With delay 1 the model is moved by u_{k-1} (rest first): with no feedback and no input cost, the
    same rollout as one whose pushes come a sample later; and not the undelayed one."""
    record = plant()._replace(input_weight=0.0)
    start = np.array([-0.1, 0.0, 0.0, 0.0])
    pushes = np.random.default_rng(3).normal(0, 1, record.steps + 1)
    later = np.concatenate([[0.0], pushes[:-1]])
    delayed = linear_feedback_cost(np.zeros(3), start, record, linear_model(), pushes, 1)
    assert delayed == pytest.approx(linear_feedback_cost(np.zeros(3), start, record, linear_model(), later, 0),
                                    rel=1e-12)
    assert delayed != pytest.approx(linear_feedback_cost(np.zeros(3), start, record, linear_model(), pushes, 0))


@pytest.mark.learning
def test_the_design_finds_a_feedback_that_balances_the_model() -> None:
    record = plant()
    start = np.array([-0.3, 0.0, 0.0, 0.0])
    model = linear_model(-2.0, 2.0)
    weak = np.array([-6.0, -1.0, 0.0])
    explorations = np.vstack([np.zeros(401), np.random.default_rng(1).normal(0, 0.5, (2, 401))])
    design = linear_design([weak], start, record, model, 2, explorations, np.random.default_rng(0))
    costs = [linear_feedback_cost(design.gains, start, record, model, row) for row in explorations]
    assert -design.model_return == pytest.approx(np.mean(costs)) and costs[1] != costs[0]  # the noise counts
    assert -design.model_return < design_cost(weak, start, record, model, explorations)
    assert max(costs) < 1e3  # it never leaves the box
    again = linear_design([weak], start, record, model, 2, explorations, np.random.default_rng(0))
    np.testing.assert_array_equal(design.gains, again.gains)
    with pytest.raises(ValueError, match="one gain per observed variable and memory"):
        linear_design([np.zeros(2)], start, record, model, 0, explorations, np.random.default_rng(0))
    with pytest.raises(ValueError, match="exploration sequences of 400 steps"):
        linear_design([weak], start, record, model, 0, np.zeros((1, 10)), np.random.default_rng(0))


def test_the_centre_values_follow_the_actors_order() -> None:
    grid = RbfGrid.build([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0], [4, 3, 5], [0.2, 0.8, 1.0], [3, 3, 3])
    gains = np.array([2.0, -0.5, 0.25])
    values = centre_values(grid, gains, 1.5)
    mesh = np.meshgrid(*[grid.centres(d) for d in range(3)], indexing="ij")
    for flat in (0, 7, 31, grid.size - 1):
        centre = np.array([m.ravel()[flat] for m in mesh])
        assert int(np.argmax(grid.dense(centre))) == flat  # the feature peaking at this centre
        assert values[flat] == np.clip(-gains @ centre, -1.5, 1.5)


def test_linear_centre_values_make_the_actor_the_design_where_saturated_ones_soften_it() -> None:
    """A stiff design on mbac-link-wheel-realistic.toml's grid (u_max 5 V): with the centres' values -k'c the
    actor's output is sat(-k'x) everywhere, so its slope at the upright is the design's; with sat(-k'c) the
    centres two spacings out are saturated and the actor there is a fifth softer (the realistic preset's
    designs lost 1.13x -> 1.55x over 60 s to it)."""
    from segctl.rl.policies.policy import RbfPolicy

    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-realistic.toml")
    settings = learner_settings(config)
    grid, gains, u_max = settings.grid, np.array([-9.47, -1.77, -0.46]), config.segway.max_input
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.6, -5.0, -5.0], [0.6, 5.0, 5.0], (200, 3))
    slopes = {}
    for saturated in (True, False):
        actor = centre_values(grid, gains, u_max, saturated)
        policy = RbfPolicy(grid, actor, np.zeros(grid.size), tuple(config.observed), u_max, settings.encoder, {})
        outputs = np.array([policy.input_for(p) for p in points])
        if not saturated:
            # up to the ripple of the tapered normalised features (about 0.01 V of the 5 V)
            np.testing.assert_allclose(outputs, np.clip(-(points @ gains), -u_max, u_max), atol=0.02)
        step = np.array([0.01, 0.0, 0.0])
        slopes[saturated] = (policy.input_for(step) - policy.input_for(-step)) / 0.02
    assert slopes[False] == pytest.approx(-gains[0], rel=0.03)  # the ripple: 2 % at the midpoint of two centres
    assert slopes[True] < 0.9 * -gains[0]


def test_held_upright_needs_two_seconds_in_a_row() -> None:
    states = np.zeros((401, 4))
    states[:, 0] = 0.5
    states[100:199, 0] = 0.05  # 99 steps: 1.98 s
    assert not held_upright(states, 0.02)
    states[100:200, 0] = 2 * np.pi + 0.05  # 100 steps, alpha wrapped
    assert held_upright(states, 0.02)


def test_a_linear_start_run_designs_once_ready_and_resumes_bit_for_bit() -> None:
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml",
                         ["learner.imagined_trials=40", "learner.linear_start=true", "learner.linear_restarts=1"])
    settings = learner_settings(config)
    fresh = Trainer(config, settings)
    first = fresh.next_trial()  # trial 1 falls: no design yet
    assert not first["balanced"] and "linear_model_return" not in first
    assert fresh.learner.arrays["mbac_linear_ready"][0] == 0.0

    def ready_trainer() -> Trainer:
        trainer = Trainer(config, settings)
        trainer.learner.arrays["mbac_linear_ready"][0] = 1.0  # as if a learning trial had held the link up
        return trainer

    straight = ready_trainer()
    records = [straight.next_trial() for _ in range(3)]
    assert np.any(straight.learner.arrays["mbac_linear_gains"])
    designed = [r for r in records if "linear_model_return" in r]
    assert designed[0] is records[0] and records[0]["linear_taken"]  # ready from the start: trial 1 designs
    assert all(r["linear_taken"] == (r["linear_model_return"] > r["actor_model_return"]) for r in designed)
    # each taken design is tested by the next real trial; one that fell is undone and designs wait
    for before, after in zip(records, records[1:]):
        assert ("linear_confirmed" in after) == before["linear_taken"]
        if after.get("linear_confirmed") is False:
            assert not after["linear_taken"] and "linear_model_return" not in after
    assert records[1]["linear_confirmed"] is False  # trial 2 fell with trial 1's design: undone
    assert not any(r["linear_policy"] for r in records)  # no design has held, so the policy is the actor
    interrupted = ready_trainer()
    interrupted.next_trial()
    saved = {name: np.array(array, copy=True) for name, array in interrupted.state().items()}
    resumed = Trainer(config, settings)
    resumed.restore(saved)
    timing = {"seconds", "imagined_seconds"}
    strip = lambda r: {k: v for k, v in r.items() if k not in timing}
    assert [strip(resumed.next_trial()) for _ in range(2)] == [strip(r) for r in records[1:]]
    for name, array in straight.state().items():
        if name != "meta":
            np.testing.assert_array_equal(resumed.state()[name], array)


@pytest.mark.learning  # trial 1's design beating the actor in the model is a learning outcome
def test_designs_from_the_first_trial_tested_without_exploration() -> None:
    """`linear_after_hold = false` designs after trial 1 already; `linear_test = "greedy"` runs the trial that
    tests a design without exploration (the generator draws as before), and only that trial."""
    overrides = ["learner.imagined_trials=40", "learner.linear_start=true", "learner.linear_restarts=1", "trials=3"]
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml",
                         [*overrides, "learner.linear_after_hold=false", 'learner.linear_test="greedy"'])
    trainer = Trainer(config, learner_settings(config))
    first = trainer.next_trial()  # trial 1 falls, and a design follows it all the same
    assert not first["balanced"] and first["linear_taken"]
    store = trainer.learner.arrays
    assert store["mbac_linear_pending"][0] == 1.0
    state = trainer.rng.bit_generator.state
    assert not np.any(trainer.exploration())  # the test of the design: the design alone
    after_test = trainer.rng.bit_generator.state
    trainer.rng.bit_generator.state = state
    store["mbac_linear_pending"][0] = 0.0
    assert np.any(trainer.exploration())  # a learning trial explores
    assert trainer.rng.bit_generator.state == after_test
    learning_test = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml", overrides)
    waiting = Trainer(learning_test, learner_settings(learning_test))
    waiting.learner.arrays["mbac_linear_pending"][0] = 1.0
    assert np.any(waiting.exploration())  # the default: a design is tested by a learning trial


@pytest.mark.learning  # trial 1's design beating the actor in the model is a learning outcome
def test_an_untested_design_is_the_policy_at_once_a_tested_one_only_after_its_test() -> None:
    """`linear_policy = "untested"`: the greedy evaluation after trial 1 is trial 1's design, as the
    identification recipe's LQR would be; by default the policy keeps what the design replaced until a
    real trial has tested it."""
    overrides = ["learner.imagined_trials=40", "learner.linear_start=true", "learner.linear_restarts=1", "trials=3",
                 "learner.linear_after_hold=false", 'learner.linear_test="greedy"']
    policies = {}
    for policy in ("tested", "untested"):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml",
                             [*overrides, f'learner.linear_policy="{policy}"'])
        trainer = Trainer(config, learner_settings(config))
        first = trainer.next_trial()
        store = trainer.learner.arrays
        assert first["linear_taken"] and store["mbac_linear_pending"][0] == 1.0
        assert first["linear_policy"] == (policy == "untested")
        policies[policy] = (store["policy_actor"].copy(), trainer.learner.actor.copy(), store["mbac_linear_fallback"].copy())
    tested_policy, tested_actor, tested_fallback = policies["tested"]
    untested_policy, untested_actor, _ = policies["untested"]
    np.testing.assert_array_equal(tested_actor, untested_actor)  # the same design, taken by the actor in both
    np.testing.assert_array_equal(untested_policy, untested_actor)  # and by the policy at once
    np.testing.assert_array_equal(tested_policy, tested_fallback)  # or not before its test
    assert np.abs(tested_policy - tested_actor).max() > 0.1


def test_the_upright_model_is_fitted_on_the_upright_transitions_only() -> None:
    config = load_config(TrainAcConfig, LINK_MEMORY, ["learner.linear_start=true", "learner.linear_upright=0.4"])
    rng = np.random.default_rng(5)
    observations = np.column_stack([rng.uniform(-1.0, 1.0, 301), rng.uniform(-3.0, 3.0, 301)])
    rows = rng.normal(size=(300, 10))
    near_law, far_law = rng.normal(size=(10, 2)), rng.normal(size=(10, 2))
    near = np.abs(observations[:-1, 0]) < 0.4
    targets = np.where(near[:, None], rows @ near_law, rows @ far_law)
    store = {"mbac_upright_gram": np.zeros((10, 10)), "mbac_upright_cross": np.zeros((10, 2))}
    model = linear_model(-3.0, 3.0)
    opts = options(config)
    fitted = upright_model(store, model, rows, targets, observations, opts)
    m = fitted.weights.shape[0]
    assert fitted.weights.shape == (5, 2, 2) and m * 2 == 10
    predicted = rows[:, :m] @ fitted.weights[:, :, 0] + rows[:, m:] @ fitted.weights[:, :, 1]
    np.testing.assert_allclose(predicted[near], targets[near], atol=1e-4)  # the upright law alone
    assert np.abs(predicted[~near] - targets[~near]).max() > 0.1
    assert list(fitted.low) == [-0.4, -3.0] and list(fitted.high) == [0.4, 3.0]  # trusted only upright


def test_the_model_can_learn_the_angle_the_policy_reads() -> None:
    """`model_link_angle = "filtered"`: mbac's model is fitted on the link angle through the policy's filter, not
    on the sensor's: its trust box on alpha is the filtered angle's range over the trial (the sensor's without)."""
    from segctl.rl.kernel.link_filter import filtered_link_angles
    from segctl.rl.learners import BetweenTrials
    from segctl.rl.learners.mbac import between_trials
    from segctl.rl.training import trial_plant

    boxes = {}
    for angle in ("sensed", "filtered"):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-memory-realistic-filtered.toml", [
            f'learner.model_link_angle="{angle}"', "learner.imagined_trials=2", "learner.linear_restarts=0",
            "learner.linear_horizon=1.0"])
        learner = Trainer(config, learner_settings(config)).learner
        steps = learner.settings.steps
        trial = learner.greedy_trial(np.array(config.trial.start_state), trial_plant(config, "trial", 1, steps))
        between_trials(BetweenTrials(learner, trial, np.random.default_rng(0), config, 1))
        boxes[angle] = (learner.arrays["mbac_low"][0], learner.arrays["mbac_high"][0])
    filtered = wrap_angle(filtered_link_angles(trial.sensed, 0.9, 0.02)[:, 0])
    sensed = wrap_angle(trial.sensed[:, 0])
    assert boxes["filtered"] == (pytest.approx(filtered.min()), pytest.approx(filtered.max()))
    assert boxes["sensed"] == (pytest.approx(sensed.min()), pytest.approx(sensed.max()))
    assert abs(boxes["filtered"][0] - boxes["sensed"][0]) + abs(boxes["filtered"][1] - boxes["sensed"][1]) > 1e-3


def test_linear_start_is_refused_where_it_cannot_run(runs_dir: Path) -> None:
    result = in_process(runs_dir, "train-ac", "--config", LINK_MEMORY, "--set", "learner.linear_start=false")
    assert_input_error(result, "learner.linear_upright is for linear_start")
    result = in_process(runs_dir, "train-ac", "--config", LINK_MEMORY, "--set", 'learner.model_link_angle="filtered"')
    assert_input_error(result, "learner.model_link_angle = 'filtered' fits the model on the angle through the policy's")
    with pytest.raises(ValueError, match="learner.model_link_angle = 'filtered' refilters the observed link angle"):
        check_on_code(load_config(TrainAcConfig, CONFIGS / "mbac-link.toml",
                                  ["link_angle_filter=0.9", 'learner.model_link_angle="filtered"']))
    result = in_process(runs_dir, "train-ac", "--config", LINK_MEMORY, "--set", 'features.ranges="auto"')
    assert_input_error(result, "learner.linear_start designs a feedback of the observed variables")
    result = in_process(runs_dir, "train-ac", "--config", LINK_MEMORY, "--set", "learner.actor_average=0.01")
    assert_input_error(result, "learner.linear_start and learner.actor_average both choose the policy")
    result = in_process(runs_dir, "train-ac", "--config", CONFIGS / "mbac-link-wheel.toml", "--set",
                        'learner.linear_test="greedy"')
    assert_input_error(result, "learner.linear_test, learner.linear_after_hold, learner.linear_centres, "
                               "learner.linear_policy, learner.linear_lqr, learner.linear_confirm_cost and "
                               "learner.linear_design_weights are for linear_start")
    result = in_process(runs_dir, "train-ac", "--config", CONFIGS / "mbac-link-wheel-linear.toml", "--set",
                        'learner.identified_wheel_angle="kinematic"', "--set", "learner.linear_lqr=true")
    assert_input_error(result, "learner.identified_wheel_angle = 'kinematic' is the identified model's column for "
                               "the wheel's angle: beta must be observed")
    result = in_process(runs_dir, "train-ac", "--config", FULL_LINEAR, "--set",
                        'learner.identified_wheel_angle="kinematic"', "--set", "learner.linear_lqr=false")
    assert_input_error(result, "with learner.linear_lqr or learner.wheel_integral")
    for override in ('learner.linear_centres="linear"', 'learner.linear_policy="untested"', "learner.linear_lqr=true",
                     "learner.linear_confirm_cost=2", "learner.linear_design_weights=[1,1,1]"):
        result = in_process(runs_dir, "train-ac", "--config", CONFIGS / "mbac-link-wheel.toml", "--set", override)
        assert_input_error(result, "learner.linear_design_weights are for linear_start")
    result = in_process(runs_dir, "train-ac", "--config", FULL_LINEAR, "--set", "learner.linear_lqr=false",
                        "--set", 'learner.identified_wheel_angle="fitted"', "--set", "learner.linear_lqr_search=true")
    assert_input_error(result, "learner.linear_lqr_search weighs a searched design against the identified LQR: set "
                               "learner.linear_lqr = true")
    result = in_process(runs_dir, "train-ac", "--config", FULL_LINEAR, "--set", "learner.linear_lqr=false",
                        "--set", 'learner.identified_wheel_angle="fitted"', "--set", "learner.linear_lqr_patience=3")
    assert_input_error(result, "learner.linear_lqr_patience counts the identified LQR's failed tests: set "
                               "learner.linear_lqr = true")
    result = in_process(runs_dir, "train-ac", "--config", FULL_LINEAR, "--set", "learner.linear_design_weights=[3,0.1,0.1]")
    assert_input_error(result, "learner.linear_design_weights is one weight per observed variable (4: alpha, "
                               "alpha_dot, beta, beta_dot), got 3")


def test_a_policy_is_scored_in_the_model_without_learning() -> None:
    config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml", ["learner.imagined_trials=3"])
    trainer = Trainer(config, learner_settings(config))
    trainer.next_trial()
    learner = trainer.learner
    grid = RbfGrid.build([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [3, 3, 3], [0.5, 0.5, 0.5], [3, 3, 3])
    weights = np.zeros((1 + 3 + grid.size, 3, 2))
    model = LearnedModel(weights, grid.record(), np.full(3, -1e9), np.full(3, 1e9), np.zeros(0), np.zeros(0),
                         np.zeros((0, 3)))  # nothing moves: each step costs the start's reward
    before = (learner.critic.copy(), learner.actor.copy())
    other = np.full_like(learner.actor, 0.5)
    start = np.array(config.trial.start_state)
    scored = learner.imagined_trial(model, start, np.zeros(401), learn=False, actor=other)
    np.testing.assert_allclose(scored.inputs, 0.5, rtol=1e-12)  # the actor given (the features sum to 1)
    np.testing.assert_array_equal(learner.critic, before[0])
    np.testing.assert_array_equal(learner.actor, before[1])
    with pytest.raises(ValueError, match="a trial that learns uses the learning actor"):
        learner.imagined_trial(model, start, np.zeros(401), actor=other)


def test_the_identified_lqr_is_the_lqr_of_the_system_its_transitions_came_from() -> None:
    """`identify` keeps the least squares of y+ = A y + b u on the transitions near the upright only (those from
    |alpha| >= 0.8 follow another law here); `identified_lqr` is then the discrete LQR of A, b on the reward's
    Q and P, with a zero gain on the input memory; with a delay, the y-part of the delayed design's LQR."""
    rng = np.random.default_rng(2)
    record = plant()
    observations = np.column_stack([rng.uniform(-1.2, 1.2, 401), rng.uniform(-2.0, 2.0, 401)])
    acted = rng.uniform(-3.0, 3.0, 400)
    following = observations[:-1] @ A.T + np.outer(acted, B)
    far = np.abs(observations[:-1, 0]) >= 0.8
    following[far] = -observations[:-1][far]  # not the upright's law: left out of the fit
    gram, cross = np.zeros((3, 3)), np.zeros((3, 2))
    assert identified_lqr(gram, cross, record) is None  # nothing fitted yet
    for k in range(400):  # each transition as a trial of one step
        identify(gram, cross, np.vstack([observations[k], following[k]]), acted[k:k + 1])
    expected = discrete_lqr(A, B, record.state_weights, record.input_weight)
    np.testing.assert_allclose(identified_lqr(gram, cross, record), [*expected, 0.0], rtol=1e-6, atol=1e-9)
    a_delayed = np.zeros((3, 3))
    a_delayed[:2, :2], a_delayed[:2, 2] = A, B
    q_delayed = np.zeros((3, 3))
    q_delayed[:2, :2] = record.state_weights
    delayed = discrete_lqr(a_delayed, np.array([0.0, 0.0, 1.0]), q_delayed + 1e-9 * np.eye(3), record.input_weight)
    np.testing.assert_allclose(identified_lqr(gram, cross, record, delay=1), [*delayed[:2], 0.0], rtol=1e-5)


@pytest.mark.learning  # the identified LQR balancing from trial 1 is a learning outcome
def test_the_identified_lqr_balances_from_the_first_trial_where_the_search_cannot() -> None:
    """mbac-link-wheel-linear.toml on seed 1: after its first (falling) trial every searched design leaves the
    model's trust box at once and none is taken, so the greedy evaluation falls; with `linear_lqr` the first
    design is the identified LQR, taken and balancing already."""
    results = {}
    for lqr in (False, True):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-linear.toml",
                             ["seed=1", "trials=1", "learner.imagined_trials=40", f"learner.linear_lqr={str(lqr).lower()}"])
        results[lqr] = Trainer(config, learner_settings(config)).next_trial()
    assert not results[False]["linear_taken"] and not results[False]["greedy_balanced"]
    assert results[True]["linear_taken"] and results[True]["linear_lqr"] and results[True]["greedy_balanced"]


def test_a_kinematic_wheel_angle_is_fitted_as_the_exact_model_has_it_from_fewer_transitions() -> None:
    """On the full state, the zero-order-hold model of Eq. 3.1.4 has the unit vector as its column for the
    wheel's angle; `identified_model` with `wheel_angle` keeps that column and fits the rest: on the exact
    model's transitions it recovers (Ad, bd), from four transitions already, where the free fit of five
    regressors is not yet determined; on noisy ones the column stays the unit vector, where the free fit's
    drifts off it."""
    config = load_config(TrainAcConfig, FULL_LINEAR, [])
    record = learner_settings(config).plant()
    wheel_angle = kinematic_wheel_angle(record, True)
    assert wheel_angle == config.observed.index("beta") and kinematic_wheel_angle(record, False) is None
    a, b = linearise(config.segway)
    order = record.observed  # the observed variables' places in the state (alpha, alpha_dot, beta, beta_dot)
    ad, bd = discretise(a, b, config.trial.sample_time)
    ad, bd = ad[np.ix_(order, order)], bd[order]
    rng = np.random.default_rng(4)
    observations, acted = rng.uniform(-0.5, 0.5, (201, 4)), rng.uniform(-2, 2, 200)
    gram, cross = np.zeros((5, 5)), np.zeros((5, 4))
    for k in range(200):
        identify(gram, cross, np.vstack([observations[k], ad @ observations[k] + bd * acted[k]]), acted[k:k + 1])
        if k == 3:
            assert identified_model(gram, cross) is None
            fitted = identified_model(gram, cross, wheel_angle)
            assert fitted is not None
            np.testing.assert_allclose(fitted[0], ad, atol=1e-6)
            np.testing.assert_allclose(fitted[1], bd, atol=1e-6)
    noisy_gram, noisy_cross = np.zeros((5, 5)), np.zeros((5, 4))
    for k in range(200):
        following = ad @ observations[k] + bd * acted[k] + rng.normal(0.0, 0.05, 4)
        identify(noisy_gram, noisy_cross, np.vstack([observations[k], following]), acted[k:k + 1])
    unit = np.eye(4)[:, wheel_angle]
    np.testing.assert_array_equal(identified_model(noisy_gram, noisy_cross, wheel_angle)[0][:, wheel_angle], unit)
    assert np.abs(identified_model(noisy_gram, noisy_cross)[0][:, wheel_angle] - unit).max() > 1e-3


@pytest.mark.learning  # the identified LQR balancing from trial 1 is a learning outcome
def test_on_the_full_state_the_kinematic_wheel_angle_balances_from_the_first_trial() -> None:
    """mbac-full-linear.toml on seed 1: the LQR of the model fitted freely on the first (falling) trial's few
    upright samples falls; with the wheel's angle kinematic it balances already."""
    results = {}
    for mode in ("fitted", "kinematic"):
        config = load_config(TrainAcConfig, FULL_LINEAR, ["seed=1", "trials=1", "learner.imagined_trials=40",
                                                          f'learner.identified_wheel_angle="{mode}"'])
        results[mode] = Trainer(config, learner_settings(config)).next_trial()
    assert results["fitted"]["linear_lqr"] and not results["fitted"]["greedy_balanced"]
    assert results["kinematic"]["linear_lqr"] and results["kinematic"]["greedy_balanced"]


def test_a_held_policy_keeps_the_last_design_that_held_whatever_the_model_rates_it() -> None:
    """`linear_policy = "held"`: once a design has held in a real trial, the policy is that design, even where the
    model rates the actor above it (here a weak design that cannot hold the link, which "tested" weighs and drops)."""
    weak = np.array([0.5, 0.0, 0.0])
    for policy in ("tested", "held"):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-linear.toml",
                             ["learner.imagined_trials=20", "learner.linear_restarts=0", f'learner.linear_policy="{policy}"'])
        trainer = Trainer(config, learner_settings(config))
        trainer.learner.arrays["mbac_linear_confirmed"][:] = weak  # as if it had held
        record = trainer.next_trial()
        design = centre_values(trainer.settings.grid, weak, 5.0, options(config).linear_centres == "saturated")
        taken = np.array_equal(trainer.learner.arrays["policy_actor"], design)
        assert record["linear_policy"] == taken == (policy == "held"), policy


def test_a_design_that_costs_far_more_than_the_last_confirmed_one_is_not_confirmed() -> None:
    """`linear_confirm_cost = 2`: the exact LQR's design holds the link in its test trial; it is confirmed where
    the last confirmed design's trial cost more than half as much (and its cost becomes the reference), and
    not where that trial cost far less (a design can hold the link while the wheel runs away)."""
    for reference, expected in ((1.0, False), (1e4, True)):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-linear.toml",
                             ["learner.imagined_trials=0", "learner.linear_confirm_cost=2", "learner.linear_restarts=0",
                              "learner.linear_horizon=8"])
        trainer = Trainer(config, learner_settings(config))
        store = trainer.learner.arrays
        gains = lqr_baseline(config).gain[[0, 2, 3]]  # on (alpha, alpha_dot, beta_dot)
        trainer.learner.actor[:] = centre_values(trainer.settings.grid, gains, 5.0, saturated=False)
        store["mbac_linear_gains"][:], store["mbac_linear_pending"][0] = gains, 1.0
        store["mbac_linear_confirmed_cost"][0] = reference
        record = trainer.next_trial()
        assert record["balanced"] and bool(record["linear_confirmed"]) == expected, record
        cost = -record["return"]
        assert store["mbac_linear_confirmed_cost"][0] == (cost if expected else reference)
        assert np.array_equal(store["mbac_linear_confirmed"], gains) == expected


def test_design_weights_are_what_the_identified_lqr_is_designed_on() -> None:
    """`linear_design_weights`: mbac-full-linear.toml's first design (the identified LQR, seed 1) is the LQR of
    the same identified model on those weights in place of the reward's; ten times the reward's weight on the
    wheel's angle stiffens its loop (a larger gain on beta), which the reward alone, in a model without the
    sensors' noise, does not ask for."""
    gains, weights = {}, [3.0, 0.1, 0.1, 0.1]
    for design_weights in (None, weights):
        overrides = ["seed=1", "trials=1", "learner.imagined_trials=5"]
        if design_weights is not None:
            overrides.append(f"learner.linear_design_weights={design_weights}")
        config = load_config(TrainAcConfig, FULL_LINEAR, overrides)
        trainer = Trainer(config, learner_settings(config))
        record = trainer.next_trial()
        assert record["linear_lqr"] and record["linear_taken"]
        store, opts = trainer.learner.arrays, options(config)
        reward_plant = trainer.settings.plant()
        expected = identified_lqr(store["mbac_identified_gram"], store["mbac_identified_cross"],
                                  design_plant(reward_plant, opts), opts.model_delay,
                                  kinematic_wheel_angle(reward_plant, True))
        np.testing.assert_allclose(store["mbac_linear_gains"], expected, rtol=1e-9)
        gains[design_weights is None] = store["mbac_linear_gains"].copy()
    beta = list(config.observed).index("beta")
    assert abs(gains[False][beta]) > 2.0 * abs(gains[True][beta])


@pytest.fixture
def negated_lqr(monkeypatch: pytest.MonkeyPatch) -> None:
    """The identified LQR replaced by its negative, which throws the link over, as a wrong identified model's
    LQR would: every test of it fails."""
    from segctl.rl.learners.mbac import linear_start

    identified = linear_start.identified_lqr

    def negated(*args: object, **kwargs: object) -> np.ndarray | None:
        gains = identified(*args, **kwargs)
        return None if gains is None else -gains

    monkeypatch.setattr(linear_start, "identified_lqr", negated)


@pytest.mark.usefixtures("negated_lqr")
def test_with_linear_lqr_search_a_design_the_model_rates_above_the_identified_lqr_replaces_it() -> None:
    """`linear_lqr_search`: until a design has held, the search runs beside the identified LQR and its design is
    taken where the model rates it higher. After the first trial the model rates every design alike (each
    leaves its trust box at once), and the (negated) LQR goes first, with or without the search. After the
    second, without the search the bad LQR is still the design (linear_lqr takes it whatever the model says);
    with the search the searched design replaces it, and the model rates it higher."""
    records = {}
    for search in (False, True):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-linear.toml",
                             ["seed=1", "trials=2", "learner.imagined_trials=20",
                              f"learner.linear_lqr_search={str(search).lower()}"])
        trainer = Trainer(config, learner_settings(config))
        records[search] = [trainer.next_trial(), trainer.next_trial()]
    assert records[False][0]["linear_lqr"] and records[True][0]["linear_lqr"]
    assert records[False][1]["linear_lqr"] and not records[True][1]["linear_lqr"]
    assert records[True][1]["linear_taken"]
    assert records[True][1]["linear_model_return"] > records[False][1]["linear_model_return"]


@pytest.mark.usefixtures("negated_lqr")
def test_with_linear_lqr_patience_the_search_designs_once_the_lqr_has_failed_that_many_tests() -> None:
    """`linear_lqr_patience = 2`: the (negated) LQR is the design after trials 1 and 2, its tests in trials 2
    and 3 fail, and after trial 3 the search designs; without the option the LQR stays the design."""
    designed_by_lqr = {}
    for patience in (0, 2):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel-linear.toml",
                             ["seed=1", "trials=3", "learner.imagined_trials=20",
                              f"learner.linear_lqr_patience={patience}"])
        trainer = Trainer(config, learner_settings(config))
        records = [trainer.next_trial() for _ in range(3)]
        assert not any(record.get("linear_confirmed", False) for record in records)
        designed_by_lqr[patience] = [record["linear_lqr"] for record in records]
        if patience:
            assert trainer.learner.arrays["mbac_linear_lqr_tests"][0] == 2
    assert designed_by_lqr == {0: [True, True, True], 2: [True, True, False]}
