"""ER-AC and MLAC (learning.algorithm) against literal dense implementations; resume, determinism, learning."""

from __future__ import annotations

import numpy as np
import pytest

from segctl.config import TrainAcConfig, validate_config
from segctl.errors import InputError
from segctl.rl.kernel.actor_critic import ActorCritic
from segctl.rl.training import Trainer, learner_settings
from segctl.segway.dynamics import INTEGRATORS, integrate
from segctl.segway.reward import observed_indices

SMALL = {
    "observed": ["alpha", "alpha_dot"],
    "features": {"counts": [9, 7], "ranges": [[-1.0, 1.0], [-6.0, 6.0]], "widths": [0.05, 2.0], "active": 5},
    "trial": {"duration": 0.1, "sample_time": 0.02},
    "learning": {"critic_rate": 0.5, "actor_rate": 0.05, "trace_decay": 0.65, "trace_tolerance": 1e-12},
}


def wrap(angle: float) -> float:
    return (angle + np.pi) % (2 * np.pi) - np.pi


class Literal:
    """The learners written out with full feature vectors, a full trace and finite-difference gradients."""

    def __init__(self, config: TrainAcConfig, settings, critic, actor, model):
        self.config, self.settings, self.grid = config, settings, settings.grid
        self.theta, self.vartheta, self.model = critic.copy(), actor.copy(), model.copy()
        self.idx = observed_indices(config.observed)
        self.u_max = config.segway.max_input
        self.gamma = config.learning.discount
        self.input_weight = config.reward.input_weight

    def observe(self, state: np.ndarray) -> np.ndarray:
        observation = state[self.idx].copy()
        observation[0] = wrap(observation[0])
        return observation

    def phi(self, observation: np.ndarray) -> np.ndarray:
        return self.grid.dense(observation)

    def sat(self, value: float) -> float:
        return float(np.clip(value, -self.u_max, self.u_max))

    def reward(self, state: np.ndarray, u: float) -> float:
        observed = self.observe(state)
        return float(-observed @ np.diag(self.config.reward.state_weights) @ observed - self.input_weight * u * u)

    def value(self, observation: np.ndarray) -> float:
        return float(self.theta @ self.phi(observation))

    def value_slope(self, observation: np.ndarray) -> np.ndarray:
        """dV/dx by central differences of the dense features (no analytic slopes)."""
        slope = np.empty(len(observation))
        for d in range(len(observation)):
            h = 1e-6 * self.grid.spacings[d]
            up, down = observation.copy(), observation.copy()
            up[d] += h
            down[d] -= h
            slope[d] = (self.value(up) - self.value(down)) / (2 * h)
        return slope

    def model_step(self, observation: np.ndarray, u: float, following: np.ndarray, reward: float) -> None:
        """Normalised LMS on [x' - x, r + P u^2] with regressors phi(x) (1, u)."""
        phi = self.phi(observation)
        regressors = np.concatenate([phi, phi * u])  # a then b
        target = np.append(following - observation, reward + self.input_weight * u * u)
        target[0] = wrap(target[0])
        for o in range(len(target)):
            coefficients = np.concatenate([self.model[:, o, 0], self.model[:, o, 1]])
            error = target[o] - coefficients @ regressors
            coefficients = coefficients + self.config.model.rate * error * regressors / (regressors @ regressors)
            self.model[:, o, 0], self.model[:, o, 1] = coefficients[: len(phi)], coefficients[len(phi):]

    def lookahead_gradient(self, observation: np.ndarray) -> float:
        phi = self.phi(observation)
        raw = float(self.vartheta @ phi)
        u = self.sat(raw)
        dims = len(observation)
        change = np.array([phi @ (self.model[:, o, 0] + self.model[:, o, 1] * u) for o in range(dims)])
        following = observation + change
        following[0] = wrap(following[0])
        slope = np.array([phi @ self.model[:, o, 1] for o in range(dims + 1)])
        gradient = slope[dims] - 2 * self.input_weight * u + self.gamma * self.value_slope(following) @ slope[:dims]
        if (raw >= self.u_max and gradient > 0) or (raw <= -self.u_max and gradient < 0):
            return 0.0
        return gradient

    def trial(self, exploration: np.ndarray, first_input: float, algorithm: str) -> list[tuple]:
        """Algorithm 1 with MLAC's or the exploration actor; returns the transitions (x, u, r, x')."""
        learning = self.config.learning
        x = np.array(self.config.trial.start_state)
        observation = self.observe(x)
        trace = np.zeros(self.grid.size)
        u = self.sat(first_input)
        delta_u = u - self.sat(self.vartheta @ self.phi(observation))
        transitions = []
        for k in range(1, self.settings.steps + 1):
            x = integrate(x, u, self.settings.sample_time, self.settings.substeps,
                          INTEGRATORS.index(self.settings.integrator), self.settings.segway)
            following = self.observe(x)
            reward = self.reward(x, u)
            policy = self.sat(self.vartheta @ self.phi(following))
            delta = reward + self.gamma * self.value(following) - self.value(observation)  # Eq. 2.1.10
            trace = learning.trace_decay * self.gamma * trace + self.phi(observation)  # Eq. 2.1.12
            self.theta = self.theta + learning.critic_rate * delta * trace  # Eq. 2.1.13
            if algorithm == "mlac":
                self.model_step(observation, u, following, reward)
                self.vartheta = self.vartheta + learning.actor_rate * self.lookahead_gradient(observation) * self.phi(observation)
            else:
                self.vartheta = self.vartheta + learning.actor_rate * delta * delta_u * self.phi(observation)  # Eq. 2.1.16
            transitions.append((observation, u, reward, following))
            u = self.sat(policy + exploration[k])
            delta_u = u - policy
            observation = following
        return transitions

    def replay(self, transitions: list[tuple], picks: np.ndarray, algorithm: str) -> None:
        replay = self.config.replay
        for pick in picks:
            observation, u, reward, following = transitions[pick]
            phi = self.phi(observation)
            delta = reward + self.gamma * self.value(following) - self.value(observation)
            self.theta = self.theta + replay.critic_rate * delta * phi
            if algorithm == "mlac":
                self.model_step(observation, u, following, reward)
                if self.config.model.critic_rate > 0:  # TD(0) on the model's transition under the policy
                    policy = self.sat(self.vartheta @ phi)
                    dims = len(observation)
                    predicted = np.array([phi @ (self.model[:, o, 0] + self.model[:, o, 1] * policy) for o in range(dims + 1)])
                    imagined = observation + predicted[:dims]
                    imagined[0] = wrap(imagined[0])
                    imagined_reward = predicted[dims] - self.input_weight * policy * policy
                    delta = imagined_reward + self.gamma * self.value(imagined) - self.value(observation)
                    self.theta = self.theta + self.config.model.critic_rate * delta * phi
                self.vartheta = self.vartheta + replay.actor_rate * self.lookahead_gradient(observation) * phi
            else:
                self.vartheta = self.vartheta + replay.actor_rate * delta * (u - self.sat(self.vartheta @ phi)) * phi


def random_learner(config: TrainAcConfig, seed: int) -> ActorCritic:
    """A learner with random weights (and model), so every term of the updates is non-zero."""
    settings = learner_settings(config)
    rng = np.random.default_rng(seed)
    learner = ActorCritic(settings, rng.normal(0, 5.0, settings.grid.size), rng.normal(0, 1.0, settings.grid.size))
    learner.model[:] = rng.normal(0, 0.1, learner.model.shape)
    return learner


@pytest.mark.parametrize("algorithm", ["ac", "mlac"])
def test_learning_trial_matches_the_literal_learner(algorithm: str) -> None:
    config = validate_config(TrainAcConfig, {**SMALL, "learning": {**SMALL["learning"], "algorithm": algorithm}})
    learner = random_learner(config, 5)
    literal = Literal(config, learner.settings, learner.critic, learner.actor, learner.model)
    exploration = np.random.default_rng(6).normal(0, 1.0, learner.settings.steps + 1)
    learner.trial(np.array(config.trial.start_state), exploration, 1.5, learn=True)
    literal.trial(exploration, 1.5, algorithm)
    np.testing.assert_allclose(learner.critic, literal.theta, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(learner.actor, literal.vartheta, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(learner.model, literal.model, rtol=1e-9, atol=1e-10)
    if algorithm == "mlac":
        changed = np.abs(learner.actor - random_learner(config, 5).actor).max()
        assert changed > 1e-4  # the lookahead step moved the actor


@pytest.mark.parametrize(("algorithm", "model_critic_rate"), [("er-ac", 0.0), ("mlac", 0.0), ("mlac", 0.4)])
def test_replay_matches_the_literal_learner(algorithm: str, model_critic_rate: float) -> None:
    data = {**SMALL, "learning": {**SMALL["learning"], "algorithm": algorithm},
            "replay": {"capacity": 3, "updates": 7, "critic_rate": 0.3, "actor_rate": 0.02},
            "model": {"critic_rate": model_critic_rate}}
    config = validate_config(TrainAcConfig, data)
    learner = random_learner(config, 7)
    literal = Literal(config, learner.settings, learner.critic, learner.actor, learner.model)
    exploration = np.random.default_rng(8).normal(0, 1.0, learner.settings.steps + 1)
    learner.trial(np.array(config.trial.start_state), exploration, -2.0, learn=True)
    transitions = literal.trial(exploration, -2.0, algorithm)
    assert learner.transitions_held == 3  # 5 steps into a ring of 3: the last three kept
    kept = transitions[-3:]
    slot_of = [(len(transitions) - 3 + i) % 3 for i in range(3)]  # where the ring put each kept transition
    picks = np.array([2, 0, 1, 1, 2, 0, 0])
    learner.replay(picks)
    by_slot = {slot: transition for slot, transition in zip(slot_of, kept)}
    literal.replay([by_slot[s] for s in range(3)], picks, algorithm)
    np.testing.assert_allclose(learner.critic, literal.theta, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(learner.actor, literal.vartheta, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(learner.model, literal.model, rtol=1e-9, atol=1e-10)


LINK = {
    "observed": ["alpha", "alpha_dot"],
    "learning": {"exploration_variance": 2.0, "exploration_every": 1, "actor_rate": 0.01, "discount": 0.99},
    "trials": 24,
    "eval_every": 4,
}
VARIANTS = {
    "er-ac": {"learning": {**LINK["learning"], "algorithm": "er-ac", "actor_rate": 0.0035},
              "replay": {"updates": 500, "capacity": 5000}},
    "mlac": {"learning": {**LINK["learning"], "algorithm": "mlac"}},
    "mlac+replay": {"learning": {**LINK["learning"], "algorithm": "mlac"},
                    "replay": {"updates": 500, "capacity": 5000, "critic_rate": 0.2, "actor_rate": 0.01}},
}


def without_timings(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


def run(config: TrainAcConfig, trials: int, trainer: Trainer | None = None) -> tuple[Trainer, list[dict]]:
    trainer = trainer or Trainer(config, learner_settings(config))
    return trainer, [trainer.next_trial() for _ in range(trials)]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_resume_is_bit_for_bit_and_seeds_are_deterministic(variant: str) -> None:
    config = validate_config(TrainAcConfig, {**LINK, **VARIANTS[variant]})
    straight, straight_records = run(config, 24)
    again, again_records = run(config, 24)
    assert without_timings(again_records) == without_timings(straight_records)
    first, first_records = run(config, 10)
    resumed = Trainer(config, learner_settings(config))
    resumed.restore({k: np.array(v) for k, v in first.state().items()})
    _, rest = run(config, 14, resumed)
    assert without_timings(first_records + rest) == without_timings(straight_records)
    for name in ("critic", "actor", "model"):
        np.testing.assert_array_equal(getattr(resumed.learner, name), getattr(straight.learner, name))
    np.testing.assert_array_equal(resumed.learner.buffer.observations, straight.learner.buffer.observations)
    other = validate_config(TrainAcConfig, {**LINK, **VARIANTS[variant], "seed": 1})
    assert without_timings(run(other, 24)[1]) != without_timings(straight_records)


@pytest.mark.learning
def test_mlac_with_replay_balances_the_link_within_40_trials() -> None:
    """Seed 0 of the link-only task: MLAC with replay balances from trial 20 (AC needs about 60)."""
    data = {**LINK, **VARIANTS["mlac+replay"], "trials": 40,
            "replay": {"updates": 4000, "capacity": 40000, "critic_rate": 0.2, "actor_rate": 0.01}}
    trainer, _ = run(validate_config(TrainAcConfig, data), 40)
    assert trainer.first_balanced_trial() is not None and trainer.first_balanced_trial() <= 40


def test_checkpoint_of_another_algorithm_is_refused() -> None:
    ac = validate_config(TrainAcConfig, LINK)
    mlac = validate_config(TrainAcConfig, {**LINK, **VARIANTS["mlac"]})
    trainer, _ = run(ac, 2)
    with pytest.raises(ValueError, match="no 'model' array"):
        Trainer(mlac, learner_settings(mlac)).restore(trainer.state())


@pytest.mark.parametrize(("data", "message"), [
    ({"learning": {"algorithm": "er-ac"}}, "needs replay.updates > 0"),
    ({"replay": {"updates": 10}}, "'ac' replays nothing"),
    ({"learning": {"algorithm": "mlac"}, "replay": {"updates": 10, "capacity": 0}}, "needs replay.capacity > 0"),
    ({"learning": {"algorithm": "sac"}}, "learning.algorithm"),
    ({"model": {"rate": 2.5}}, "model.rate"),
    ({"learning": {"algorithm": "mlac"}, "model": {"critic_rate": 0.3}}, "its updates run on replayed states"),
])
def test_inconsistent_learner_settings_are_refused(data: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        validate_config(TrainAcConfig, data)


@pytest.mark.parametrize(("preset", "algorithm"), [
    ("ac-link.toml", "ac"), ("ac-link-wheel.toml", "ac"), ("ac-full.toml", "ac"), ("mlac-link-wheel.toml", "mlac"),
])
def test_pending_trace_updates_equal_direct_ones(preset: str, algorithm: str) -> None:
    """The preset's own trace window (20 to 37 entries, evicted many times in a 400-step trial), 3 trials."""
    from conftest import CONFIGS

    from segctl.config import read_toml

    weights = {}
    for update in ("direct", "pending"):
        data = read_toml(CONFIGS / preset)
        data["learning"].update(trace_update=update, algorithm=algorithm)
        config = validate_config(TrainAcConfig, {**data, "trials": 3})
        trainer, _ = run(config, 3)
        assert trainer.settings.trace_window < trainer.settings.steps
        weights[update] = (trainer.learner.critic.copy(), trainer.learner.actor.copy())
    (critic_d, actor_d), (critic_p, actor_p) = weights["direct"], weights["pending"]
    assert np.abs(critic_d).max() > 1.0
    np.testing.assert_allclose(critic_p, critic_d, rtol=1e-9, atol=1e-9 * np.abs(critic_d).max())
    np.testing.assert_allclose(actor_p, actor_d, rtol=1e-9, atol=1e-9 * np.abs(actor_d).max())
