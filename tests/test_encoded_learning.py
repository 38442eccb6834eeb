"""Actor-critic on the encoded state (Algorithm 3): observation, reward, auto layout, learning, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, assert_input_error, run_dirs, setup_run

from segctl.collection import collect
from segctl.config import CollectConfig, SaeConfig, TrainAcConfig, validate_config
from segctl.rl.kernel.actor_critic import ActorCritic, learner_observation
from segctl.rl.training import Trainer, build_grid, learner_settings
from segctl.sae.metrics import code_ranges
from segctl.sae.model import StackedAutoencoder, save_model
from segctl.sae.encoder_kernel import encoder_work
from segctl.sae.train import train_sae
from segctl.segway.reward import quadratic_reward


@pytest.fixture(scope="module")
def encoder() -> tuple[StackedAutoencoder, list[tuple[float, float]]]:
    """A small encoder trained on a short collect-wide data set."""
    data = collect(validate_config(CollectConfig, {
        "duration": 4.0, "sample_time": 0.01, "episodes": 12, "falling_fraction": 0.34, "seed": 2,
        "initial_state_spread": [3.14, 3.0, 6.0, 10.0], "controller": {"excitation_std": 2.0, "excitation_hold": 5},
    }))
    states = data.state.copy()
    states[:, 0] = (states[:, 0] + np.pi) % (2 * np.pi) - np.pi
    model = train_sae(states, validate_config(SaeConfig, {
        "layers": [4, 32, 3], "variable_weights": [1, 0.01, 1, 1], "pretrain": {"iterations": [2, 2]},
        "finetune": {"iterations": 25},
    }))
    ranges = [(r["p01"], r["p99"]) for r in code_ranges(model.encode(states))]
    return model, ranges


DRL = {
    "observed": ["alpha", "alpha_dot", "beta_dot"], "trials": 60, "eval_every": 5,
    "features": {"counts": [12, 12, 12], "ranges": "auto", "widths": "auto", "auto_margin": 0.25},
    "reward": {"state_weights": [3.0, 0.1, 0.1]},
    "learning": {"exploration_variance": 2.0, "exploration_every": 1, "actor_rate": 0.02},
}


def test_encoded_observation_is_the_encoder_of_the_true_state(encoder) -> None:
    model, _ = encoder
    arrays = model.encoder_arrays()
    rng = np.random.default_rng(0)
    for _ in range(5):
        state = rng.uniform(-1, 1, 4) * np.array([6.0, 3.0, 8.0, 20.0])  # alpha beyond pi too
        out = np.empty(3)
        learner_observation(state, np.zeros(0, dtype=np.int64), arrays.record(), out, encoder_work(arrays.record(), 4))
        wrapped = state.copy()
        wrapped[0] = (wrapped[0] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(out, model.encode(wrapped[None])[0], rtol=1e-5, atol=1e-5)


def test_reward_does_not_depend_on_the_encoder(encoder) -> None:
    model, ranges = encoder
    config = validate_config(TrainAcConfig, DRL)
    plain_config = validate_config(TrainAcConfig, {**DRL, "features": {"counts": [12, 12, 12], "ranges": [[-3.2, 3.2], [-25, 25], [-25, 25]], "widths": [0.3, 5.0, 5.0]}})
    encoded = ActorCritic(learner_settings(config, model.encoder_arrays(), build_grid(config, ranges)))
    plain = ActorCritic(learner_settings(plain_config))
    start = np.array(config.trial.start_state)
    exploration = np.random.default_rng(1).normal(0, 1, 401)
    a = encoded.trial(start, exploration, 1.0, learn=False)  # zero actor: both apply the same inputs
    b = plain.trial(start, exploration, 1.0, learn=False)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    indices = np.array([0, 2, 3])
    q = np.diag([3.0, 0.1, 0.1])
    direct = [quadratic_reward(a.states[k + 1], a.inputs[k], indices, q, 0.01) for k in range(400)]
    np.testing.assert_allclose(a.rewards, direct)


def test_auto_layout_covers_the_stored_code_range(encoder) -> None:
    _, ranges = encoder
    config = validate_config(TrainAcConfig, DRL)
    grid = build_grid(config, ranges)
    for d, (low, high) in enumerate(ranges):
        assert grid.lows[d] <= low and grid.highs[d] >= high
        assert grid.lows[d] == pytest.approx(low - 0.25 * (high - low))
        assert grid.widths[d] == pytest.approx((0.9 * grid.spacings[d]) ** 2)
    with pytest.raises(ValueError, match="needs stored code ranges"):
        build_grid(config, None)


@pytest.mark.learning
def test_short_encoded_learning_run_improves(encoder) -> None:
    model, ranges = encoder
    # the link-only reward learns within tens of trials, also through the code
    config = validate_config(TrainAcConfig, {**DRL, "observed": ["alpha", "alpha_dot"], "reward": {"state_weights": [3.0, 0.3]}})
    trainer = Trainer(config, learner_settings(config, model.encoder_arrays(), build_grid(config, ranges)))
    for _ in range(config.trials):
        trainer.next_trial()
    returns = [r for _, _, r in trainer.evaluations]
    assert max(returns[-3:]) > returns[0] + 100


@pytest.fixture
def sae_run(runs_dir: Path) -> Path:
    setup_run(runs_dir, "collect", "--config", CONFIGS / "collect-wide.toml", "--set", "episodes=6", "--set", "duration=2")
    return setup_run(runs_dir, "train-sae", "--data", "latest", "--config", CONFIGS / "sae-wide.toml",
                     "--set", "finetune.iterations=2", "--set", "pretrain.iterations=[1,1,1]")


@pytest.mark.learning
@pytest.mark.parametrize("algorithm", ["er-ac", "mlac"])
def test_every_algorithm_learns_on_the_code_with_the_true_reward(encoder, algorithm: str) -> None:
    """er-ac and mlac through the encoder: rewards of the true state, the model in the code's space, learning."""
    model, ranges = encoder
    data = {**DRL, "observed": ["alpha", "alpha_dot"], "reward": {"state_weights": [3.0, 0.3]},
            "learning": {**DRL["learning"], "algorithm": algorithm, "actor_rate": 0.01},
            "replay": {"updates": 800, "capacity": 20000, "critic_rate": 0.2, "actor_rate": 0.002 if algorithm == "er-ac" else 0.01}}
    config = validate_config(TrainAcConfig, data)
    settings = learner_settings(config, model.encoder_arrays(), build_grid(config, ranges))
    assert not settings.plant().periodic.any()  # a code has no angle to wrap
    trainer = Trainer(config, settings)
    for _ in range(config.trials):
        trainer.next_trial()
    greedy = trainer.last_greedy
    indices, q = np.array([0, 2]), np.diag([3.0, 0.3])
    direct = [quadratic_reward(greedy.states[k + 1], greedy.inputs[k], indices, q, 0.01) for k in range(400)]
    np.testing.assert_allclose(greedy.rewards, direct)
    returns = [r for _, _, r in trainer.evaluations]
    assert max(returns[-3:]) > returns[0] + 100
    if algorithm == "mlac":  # the learned model predicts the code's change: not all zero, and finite
        assert np.isfinite(trainer.learner.model).all() and np.abs(trainer.learner.model).max() > 1e-3


@pytest.mark.parametrize("algorithm", ["ac", "mlac"])
def test_train_ac_with_encoder_through_the_cli(segctl, runs_dir: Path, sae_run: Path, algorithm: str) -> None:
    segctl("train-ac", "--config", CONFIGS / "drl.toml", "--encoder", sae_run.name, "--set", "trials=3",
           "--set", f'learning.algorithm="{algorithm}"', check=True)
    (run,) = run_dirs(runs_dir, "train-ac")
    assert json.loads((run / "run.json").read_text())["parents"] == [sae_run.name]
    with np.load(run / "policy.npz", allow_pickle=False) as policy:
        assert policy["encoder_shapes"].tolist() == [[64, 4], [64, 64], [3, 64]]
    segctl("evaluate", run.name, "--set", "random_starts=1", check=True)


def test_encoder_bad_input(segctl_in_process, runs_dir: Path, sae_run: Path) -> None:
    segctl = segctl_in_process  # refusals: no process of their own
    drl = ["--config", CONFIGS / "drl.toml", "--set", "trials=2"]
    collect_run = run_dirs(runs_dir, "collect")[0].name
    cases = [
        (["--encoder", collect_run], "is a collect run; expected train-sae"),
        (["--encoder", "nothing-like-this"], "no run matches"),
        (["--encoder", sae_run.name, "--set", "features.counts=[30, 30]", "--set", "features.active=5"], "3-D code but features.counts has 2"),
    ]
    for arguments, message in cases:
        result = segctl("train-ac", *drl, *arguments)
        assert_input_error(result, message)
    assert segctl("train-ac", *drl).returncode == 2  # auto ranges without an encoder

    # what cannot run on a code is refused with explicit ranges too, before a run exists (issue 37)
    mbac = ["--config", CONFIGS / "drl-mbac.toml", "--encoder", sae_run.name, "--set", "trials=1",
            "--set", "features.ranges=[[-3.0, 3.0], [-3.0, 3.0], [-3.0, 3.0]]"]
    before = len(run_dirs(runs_dir, "train-ac"))
    for option, message in (("learner.linear_start=true", "does not run on a code"),
                            ('learner.imagined_actor="lookahead"', "needs the observed variables")):
        assert_input_error(segctl("train-ac", *mbac, "--set", option), message)
    assert len(run_dirs(runs_dir, "train-ac")) == before

    description = json.loads((sae_run / "model.json").read_text())
    description.pop("code_ranges")
    (sae_run / "model.json").write_text(json.dumps(description))
    result = segctl("train-ac", *drl, "--encoder", sae_run.name)
    assert_input_error(result, "stored no code ranges")

    wrong = StackedAutoencoder([5, 8, 3])
    save_model(wrong, sae_run, {"code_ranges": []})
    result = segctl("train-ac", *drl, "--encoder", sae_run.name)
    assert_input_error(result, "takes 5 inputs")

    info = json.loads((sae_run / "run.json").read_text())
    info["status"] = "failed"
    (sae_run / "run.json").write_text(json.dumps(info))
    result = segctl("train-ac", *drl, "--encoder", sae_run.name)
    assert_input_error(result, "not completed")
    assert not run_dirs(runs_dir, "train-ac")
