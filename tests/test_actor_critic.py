"""Algorithm 1 against a direct dense implementation, learning, determinism, resume."""

from __future__ import annotations

import numpy as np
import pytest

from segctl.config import TrainAcConfig, validate_config
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic, trace_window
from segctl.rl.policies.policy import RbfPolicy, env_for, rollout
from segctl.rl.training import Trainer, learner_settings
from segctl.sae.encoder_kernel import EncoderArrays
from segctl.segway.dynamics import INTEGRATORS, integrate
from segctl.segway.reward import observed_indices

SMALL = {
    "observed": ["alpha", "alpha_dot"],
    "features": {"counts": [5, 4], "ranges": [[-1.0, 1.0], [-6.0, 6.0]], "widths": [0.2, 4.0], "active": 5},
    "trial": {"duration": 0.1, "sample_time": 0.02},
    "learning": {"critic_rate": 0.5, "actor_rate": 0.05, "trace_decay": 0.65},
}


def dense_algorithm_1(config: TrainAcConfig, settings, exploration: np.ndarray, first_input: float,
                      theta: np.ndarray | None = None, vartheta: np.ndarray | None = None):
    """Algorithm 1 written out with full feature vectors and a full (untruncated) trace; with
    `learning.actor_lag` L, line 12 pairs delta_k with the exploration and features of step k - 1 - L."""
    grid = settings.grid
    u_max = config.segway.max_input
    learning = config.learning
    theta = np.zeros(grid.size) if theta is None else theta.copy()
    vartheta = np.zeros(grid.size) if vartheta is None else vartheta.copy()
    trace = np.zeros(grid.size)
    idx = observed_indices(config.observed)
    poles = np.array(config.input_memory)
    memory = np.zeros(len(poles))  # h_0: the input memory at rest

    def phi(state: np.ndarray) -> np.ndarray:
        observation = state[idx].copy()
        observation[0] = (observation[0] + np.pi) % (2 * np.pi) - np.pi
        return grid.dense(np.concatenate([observation, memory]))

    def sat(value: float) -> float:
        return float(np.clip(value, -u_max, u_max))

    x = np.array(config.trial.start_state)
    phi_prev = phi(x)
    u = sat(first_input)
    delta_u = u - sat(vartheta @ phi_prev)
    q = np.diag(config.reward.state_weights)
    acted: list[tuple[float, np.ndarray]] = []  # (Delta u, phi) of every step so far
    for k in range(1, settings.steps + 1):
        x = integrate(x, u, settings.sample_time, settings.substeps, INTEGRATORS.index(settings.integrator),
                      settings.segway)  # apply u_{k-1}
        memory = poles * memory + (1 - poles) * u  # h_k remembers u_{k-1}
        observed = x[idx].copy()
        observed[0] = (observed[0] + np.pi) % (2 * np.pi) - np.pi
        reward = -observed @ q @ observed - config.reward.input_weight * u * u  # Eq. 3.1.6
        phi_k = phi(x)
        policy = sat(vartheta @ phi_k)  # Algorithm 1 line 7, before the updates
        delta = reward + learning.discount * theta @ phi_k - theta @ phi_prev  # line 9
        trace = learning.trace_decay * learning.discount * trace + phi_prev  # line 10, accumulating
        theta = theta + learning.critic_rate * delta * trace  # line 11
        acted.append((delta_u, phi_prev))
        if k - 1 >= learning.actor_lag:  # line 12, for the exploration that acted actor_lag samples ago
            lagged_delta_u, lagged_phi = acted[k - 1 - learning.actor_lag]
            vartheta = vartheta + learning.actor_rate * delta * lagged_delta_u * lagged_phi
        u = sat(policy + exploration[k])
        delta_u = u - policy
        phi_prev = phi_k
    return theta, vartheta


def test_kernel_matches_dense_algorithm_1() -> None:
    config = validate_config(TrainAcConfig, SMALL)
    settings = learner_settings(config)
    assert settings.trace_window > settings.steps  # no truncation within this short trial
    rng = np.random.default_rng(3)
    exploration = rng.normal(0, 1.0, settings.steps + 1)
    learner = ActorCritic(settings)
    learner.trial(np.array(config.trial.start_state), exploration, 2.5, learn=True)
    theta, vartheta = dense_algorithm_1(config, settings, exploration, 2.5)
    assert np.abs(theta).max() > 1e-3 and np.abs(vartheta).max() > 1e-5  # the step did learn
    np.testing.assert_allclose(learner.critic, theta, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(learner.actor, vartheta, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("lag", [1, 2])
def test_an_actor_lag_pairs_each_td_error_with_the_exploration_that_many_samples_earlier(lag: int) -> None:
    config = validate_config(TrainAcConfig, {**SMALL, "learning": {**SMALL["learning"], "actor_lag": lag}})
    settings = learner_settings(config)
    exploration = np.random.default_rng(5).normal(0, 1.0, settings.steps + 1)
    learner = ActorCritic(settings)
    learner.trial(np.array(config.trial.start_state), exploration, 2.5, learn=True)
    theta, vartheta = dense_algorithm_1(config, settings, exploration, 2.5)
    unlagged = ActorCritic(learner_settings(validate_config(TrainAcConfig, SMALL)))
    unlagged.trial(np.array(config.trial.start_state), exploration, 2.5, learn=True)
    assert np.abs(vartheta).max() > 1e-5 and not np.allclose(unlagged.actor, vartheta)  # the lag changed it
    np.testing.assert_allclose(learner.critic, theta, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(learner.actor, vartheta, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_a_learning_trial_steps_exactly_as_the_simulator(integrator: str) -> None:
    # The trial moves its state in place (no row view per step): every sample must still be the
    # simulator's own step from the one before, to the last bit, with either integrator.
    config = validate_config(TrainAcConfig, {**SMALL, "integrator": integrator, "trial": {"duration": 1.0,
                                                                                           "sample_time": 0.02}})
    settings = learner_settings(config)
    result = ActorCritic(settings).trial(np.array(config.trial.start_state),
                                         np.random.default_rng(4).normal(0, 1.0, settings.steps + 1), 1.5, learn=True)
    code = INTEGRATORS.index(integrator)
    for k in range(settings.steps):
        expected = integrate(result.states[k], result.inputs[k], settings.sample_time, settings.substeps, code,
                             settings.segway)
        assert np.array_equal(result.states[k + 1], expected), f"step {k + 1} of {integrator}"
    assert np.ptp(result.states[:, 0]) > 0.05  # the link moved


def test_kernel_with_an_input_memory_matches_dense_algorithm_1_on_the_filtered_inputs() -> None:
    """The learner observes (alpha, alpha_dot, h) with h_k = rho h_{k-1} + (1 - rho) u_{k-1}, h_0 = 0."""
    data = {**SMALL, "input_memory": [0.6],
            "features": {"counts": [5, 4, 3], "ranges": [[-1.0, 1.0], [-6.0, 6.0], [-5.0, 5.0]],
                         "widths": [0.2, 4.0, 6.0], "active": 5}}
    config = validate_config(TrainAcConfig, data)
    settings = learner_settings(config)
    exploration = np.random.default_rng(5).normal(0, 1.5, settings.steps + 1)
    learner = ActorCritic(settings)
    learner.trial(np.array(config.trial.start_state), exploration, 4.0, learn=True)
    theta, vartheta = dense_algorithm_1(config, settings, exploration, 4.0)
    slower = dense_algorithm_1(config.model_copy(update={"input_memory": [0.95]}), settings, exploration, 4.0)[0]
    assert np.abs(theta - slower).max() > 1e-3  # what the memory holds changes what the critic learns
    np.testing.assert_allclose(learner.critic, theta, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(learner.actor, vartheta, rtol=1e-10, atol=1e-13)


def test_input_memory_needs_its_grid_dimensions() -> None:
    three = {"counts": [5, 4, 3], "ranges": [[-1.0, 1.0], [-6.0, 6.0], [-5.0, 5.0]], "widths": [0.2, 4.0, 6.0]}
    with pytest.raises(ValueError, match=r"features.counts has 2 entries, but the learner observes 3 variables: "
                                         r"\['alpha', 'alpha_dot'\] and 1 input memory"):
        learner_settings(validate_config(TrainAcConfig, {**SMALL, "input_memory": [0.6]}))
    with pytest.raises(ValueError, match=r"features.counts has 3 entries, but the learner observes 2 variables"):
        learner_settings(validate_config(TrainAcConfig, {**SMALL, "features": three}))
    with pytest.raises(InputError, match=r"input_memory.0: Input should be less than 1 \(got 1.0\)"):
        validate_config(TrainAcConfig, {**SMALL, "input_memory": [1.0]})


def test_kernel_matches_dense_algorithm_1_on_the_thesis_grid_over_whole_trials() -> None:
    """ac-link.toml's 30 x 30 grid, two whole 400-step trials, the trace kept over the whole trial.

    With the taper the window holds every non-zero feature, so the sparse kernel is the dense
    algorithm exactly; with `window = "nearest"` it is not (the left-out features are not zero).
    """
    from conftest import CONFIGS

    from segctl.config import read_toml

    data = read_toml(CONFIGS / "ac-link.toml")
    data["learning"]["trace_tolerance"] = 1e-300  # no truncation: the literal trace is the whole history
    config = validate_config(TrainAcConfig, data)
    settings = learner_settings(config)
    assert settings.steps == 400 and settings.trace_window >= 400 and settings.grid.size == 900
    rng = np.random.default_rng(4)
    learner = ActorCritic(settings)
    theta, vartheta = np.zeros(900), np.zeros(900)
    for first_input in (2.0, -1.0):
        exploration = rng.normal(0, np.sqrt(2.0), settings.steps + 1)
        learner.trial(np.array(config.trial.start_state), exploration, first_input, learn=True)
        theta, vartheta = dense_algorithm_1(config, settings, exploration, first_input, theta, vartheta)
    assert np.abs(vartheta).max() > 1e-2  # it learned something
    np.testing.assert_allclose(learner.critic, theta, rtol=1e-8, atol=1e-9 * np.abs(theta).max())
    np.testing.assert_allclose(learner.actor, vartheta, rtol=1e-8, atol=1e-9 * np.abs(vartheta).max())


def test_trace_window_follows_tolerance() -> None:
    assert trace_window(0.65, 0.97, 1e-4) == 20  # 0.6305^19 >= 1e-4 > 0.6305^20
    assert (0.65 * 0.97) ** 19 >= 1e-4 > (0.65 * 0.97) ** 20  # the window's definition
    assert trace_window(0.0, 0.97, 1e-4) == 1


LINK = {
    "observed": ["alpha", "alpha_dot"],
    "learning": {"exploration_variance": 2.0, "exploration_every": 1},
    "trials": 60,
    "eval_every": 5,
}


def train(config: TrainAcConfig, trials: int | None = None) -> tuple[Trainer, list[dict]]:
    trainer = Trainer(config, learner_settings(config))
    records = [trainer.next_trial() for _ in range(trials or config.trials)]
    return trainer, records


def without_timings(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


def test_short_learning_run_improves_greedy_return() -> None:
    config = validate_config(TrainAcConfig, LINK)
    trainer, _ = train(config)
    returns = [r for _, _, r in trainer.evaluations]
    assert returns[-1] > returns[0] + 100  # from falling (about -1300) towards balancing
    assert max(returns[-3:]) > -200


def test_same_seed_same_metrics_and_weights() -> None:
    config = validate_config(TrainAcConfig, {**LINK, "trials": 15})
    first, first_records = train(config)
    second, second_records = train(config)
    assert without_timings(first_records) == without_timings(second_records)
    np.testing.assert_array_equal(first.learner.actor, second.learner.actor)
    other, other_records = train(validate_config(TrainAcConfig, {**LINK, "trials": 15, "seed": 1}))
    assert without_timings(other_records) != without_timings(first_records)


def test_restored_trainer_continues_bit_for_bit() -> None:
    config = validate_config(TrainAcConfig, {**LINK, "trials": 30})
    straight, straight_records = train(config)
    first, first_records = train(config, 12)
    resumed = Trainer(config, learner_settings(config))
    resumed.restore({k: np.array(v) for k, v in first.state().items()})
    rest = [resumed.next_trial() for _ in range(18)]
    assert without_timings(first_records + rest) == without_timings(straight_records)
    np.testing.assert_array_equal(resumed.learner.critic, straight.learner.critic)
    assert resumed.first_balanced_trial() == straight.first_balanced_trial()


def test_rollout_path_reproduces_the_greedy_kernel() -> None:
    config = validate_config(TrainAcConfig, {**LINK, "trials": 40})
    trainer, _ = train(config)
    greedy = trainer.learner.greedy_trial(np.array(config.trial.start_state))
    policy = RbfPolicy(trainer.settings.grid, trainer.learner.actor, trainer.learner.critic,
                       tuple(config.observed), 5.0, EncoderArrays.none(), {})
    trajectory = rollout(policy, env_for(config), np.array(config.trial.start_state))
    np.testing.assert_allclose(trajectory.states, greedy.states, rtol=1e-7, atol=1e-9)
    assert trajectory.total_reward == pytest.approx(greedy.total_reward, rel=1e-7)


def test_rollout_path_reproduces_the_greedy_kernel_with_an_input_memory() -> None:
    """The policy's memory advances as the kernel's and starts from rest in every episode."""
    data = {**LINK, "trials": 30, "input_memory": [0.9],
            "features": {"counts": [30, 30, 9], "ranges": [[-3.141592653589793, 3.141592653589793], [-25.0, 25.0],
                                                           [-5.0, 5.0]], "widths": [0.035, 2.5, 1.0]}}
    config = validate_config(TrainAcConfig, data)
    trainer, _ = train(config)
    greedy = trainer.learner.greedy_trial(np.array(config.trial.start_state))
    policy = RbfPolicy(trainer.settings.grid, trainer.learner.actor, trainer.learner.critic,
                       tuple(config.observed), 5.0, EncoderArrays.none(), {}, np.array([0.9]))
    env = env_for(config)
    for _ in range(2):  # the second episode starts from rest again
        trajectory = rollout(policy, env, np.array(config.trial.start_state))
        np.testing.assert_allclose(trajectory.states, greedy.states, rtol=1e-7, atol=1e-9)
    expected = np.zeros(1)
    for u in trajectory.inputs:
        expected = 0.9 * expected + 0.1 * u
    np.testing.assert_allclose(policy.memory, expected, rtol=1e-7, atol=1e-9)
    assert np.abs(policy.memory).max() > 1e-3
