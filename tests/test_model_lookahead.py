"""mbac's lookahead actor (rl/kernel/model_lookahead.py): its dQ/du against a finite difference of Q through the
model, and what a run with it does."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from segctl.config import TrainAcConfig, load_config
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.kernel.features import window_sizes
from segctl.rl.kernel.learned_model import (
    LearnedModel,
    accumulate,
    least_squares_weights,
    model_features,
    model_step_work,
    observed_variables,
    predicted_change,
    trial_rows,
)
from segctl.rl.learners.mbac import model_grid, options
from segctl.rl.kernel.model_lookahead import lookahead_gradient_through_model, model_input_response
from segctl.rl.kernel.process_model import model_work
from segctl.rl.kernel.records import SparseFeatures, Transition
from segctl.rl.training import Trainer, learner_settings
from segctl.rl.kernel.updates import empty_trace
from segctl.segway.angles import wrap_angle

LINK_MEMORY = CONFIGS / "mbac-link-memory.toml"


def fitted(config: TrainAcConfig) -> tuple[ActorCritic, LearnedModel]:
    """A learner on (alpha, alpha_dot, its input memory) and the preset's model (input filters, history)
    fitted on one random-input trial."""
    settings = learner_settings(config)
    learner = ActorCritic(settings)
    real = learner.trial(np.array(config.trial.start_state), np.random.default_rng(1).normal(0, 1, 401), 0.5, True)
    opts = options(config)
    grid, poles = model_grid(config, settings.grid), np.array(opts.input_filters)
    observed = settings.observed_indices
    data = trial_rows(observed_variables(real.states, observed), real.inputs, observed == 0, grid, poles, opts.history)
    gram, cross = np.zeros((data.rows.shape[1],) * 2), np.zeros((data.rows.shape[1], 2))
    accumulate(gram, cross, data.rows, data.targets)
    hidden = np.zeros(len(poles) + 2)
    model = LearnedModel(least_squares_weights(gram, cross, 1e-3), grid.record(), np.full(2, -1e9), np.full(2, 1e9),
                         poles, hidden, np.zeros((0, 2)))
    return learner, model


def test_the_lookahead_gradient_is_the_derivative_of_q_through_the_model() -> None:
    """dQ/du = d/du [r(y'(u), u) + gamma V(y'(u), h'(u))] at u = sat(pi(x)), by central differences, with
    the model's drift and slope the same prediction as its step's."""
    config = load_config(TrainAcConfig, LINK_MEMORY, ["learning.trace_update=\"direct\""])
    learner, model = fitted(config)
    settings = learner.settings
    rng = np.random.default_rng(2)
    learner.critic[:] = rng.normal(0, 5, learner.critic.shape)
    learner.actor[:] = rng.normal(0, 0.5, learner.actor.shape)
    grid, plant, _, rates = learner._records
    y, memory = np.array([0.31, -1.7]), np.array([0.8])
    hidden = np.array([0.4, -0.2, 0.9, 0.1, 0.01, -0.03])  # the model's four input filters and its history
    work = model_step_work(plant, model)
    work.observation[:], work.hidden[:] = y, hidden
    n = model_features(y, hidden, model.grid, work.indices, work.values, work.scratch, work.starts)
    assert n == work.indices.shape[0]
    scratch = model_work(3, window_sizes(grid)[1])
    model_input_response(model.weights, work, scratch.prediction, scratch.slope)
    change = np.empty(2)
    predicted_change(model.weights, work.indices, work.values, n, 1.3, change, model.input_breaks)
    np.testing.assert_allclose(change, scratch.prediction[:2] + 1.3 * scratch.slope[:2], rtol=1e-12, atol=1e-12)

    x = np.concatenate([y, memory])
    indices, values = settings.grid.sparse(x)
    policy = float(learner.actor[indices] @ values)
    assert abs(policy) < settings.segway[14]  # not saturated: the derivative exists
    trace = empty_trace(1, *window_sizes(grid)[:1], 3, window_sizes(grid)[1])
    step = Transition(x, x, 0.0, 0.0, 0.0, 0.0)
    gradient = lookahead_gradient_through_model(learner._weights(), grid, SparseFeatures(indices, values, len(indices)),
                                                step, plant, rates, scratch, trace)

    drift, slope = scratch.prediction[:2].copy(), scratch.slope[:2].copy()
    rho = settings.input_memory[0]
    q, p = settings.state_weights, settings.input_weight

    def lookahead_q(u: float) -> float:
        following = y + drift + u * slope
        following[0] = wrap_angle(following[0])
        reward = -following @ q @ following - p * u * u
        after = np.concatenate([following, [rho * memory[0] + (1 - rho) * u]])
        return reward + rates.discount * settings.grid.values_sparse(learner.critic, after)

    h = 1e-6
    numeric = (lookahead_q(policy + h) - lookahead_q(policy - h)) / (2 * h)
    assert gradient == pytest.approx(numeric, rel=1e-5)
    assert abs(gradient) > 1e-3  # a gradient that could be told from zero


@pytest.mark.learning
def test_a_run_with_the_lookahead_actor_balances_link_and_wheel_in_a_few_trials() -> None:
    """On a 20 x 12 x 12 grid with 200 imagined trials a real trial: balanced by trial 8, and not the
    exploration actor's weights. The margin is from runs under three CPU profiles (native AVX-512,
    x86-64-v3, x86-64-v2; docs/reproducibility.md): seed 0 balanced from trial 3, 7 and 3, seeds 0-3
    never later than 7; the old bound of 4 held only where it was tuned."""
    base = ["learner.imagined_trials=200", "features.counts=[20,12,12]", 'features.widths="auto"', "features.active=5",
            "eval_every=1"]
    trainers = {}
    for actor, trials in (("exploration", 2), ("lookahead", 8)):
        config = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml",
                             [*base, f"trials={trials}", f"learner.imagined_actor=\"{actor}\""])
        trainer = Trainer(config, learner_settings(config))
        for trial in range(config.trials):
            trainer.next_trial()
            if trial == 1:
                trainers[f"{actor} after 2"] = trainer.learner.actor.copy()
        trainers[actor] = trainer
    lookahead = trainers["lookahead"]
    assert lookahead.first_balanced_trial() is not None and lookahead.first_balanced_trial() <= 8
    assert not np.array_equal(trainers["lookahead after 2"], trainers["exploration after 2"])


def test_the_lookahead_actor_is_refused_on_a_code() -> None:
    with pytest.raises(InputError, match="learner.imagined_actor = 'lookahead' needs the observed variables"):
        load_config(TrainAcConfig, LINK_MEMORY, ['features.ranges="auto"', 'learner.imagined_actor="lookahead"',
                                                 "learner.linear_start=false", "learner.linear_upright=0"])


def test_a_learner_on_a_code_refuses_the_lookahead_actor() -> None:
    from test_mbac import fitted_model, linear_code_learner, small_config

    config = small_config()
    learner = linear_code_learner(config)
    real = ActorCritic(learner_settings(config)).trial(np.array(config.trial.start_state), np.zeros(401), 0.5, True)
    model = fitted_model(config, real)
    with pytest.raises(ValueError, match="the lookahead actor needs the observed variables"):
        learner.imagined_trial(model, np.array(config.trial.start_state), np.zeros(401), lookahead=True)
