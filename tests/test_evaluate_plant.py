"""`segctl evaluate --horizon --plant --plant-draws`: held, fell and drift over a minute, on many plants."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from segctl.evaluation import judge
from segctl.config import TrainAcConfig, load_config, plant_file_overrides
from segctl.rl.policies.policy import ObserverLqrPolicy, Trajectory, env_for, rollout
from segctl.segway.plant import PlantConfig

from conftest import CONFIGS, REPO, in_process, run_dirs

sys.path.insert(0, str(REPO))  # benchmarks/, as the scripts are run from the repository

REALISTIC = CONFIGS / "plant-realistic.toml"


def trajectory(alphas: np.ndarray, beta_dot: float) -> Trajectory:
    steps = len(alphas) - 1
    states = np.zeros((steps + 1, 4))
    states[:, 0] = alphas
    states[:, 3] = beta_dot
    states[:, 1] = beta_dot * 0.02 * np.arange(steps + 1)
    return Trajectory(states, np.zeros(steps), -np.ones(steps))


def test_a_policy_that_rolls_away_is_held_with_its_drift_and_one_that_falls_is_fell() -> None:
    steps = 3000  # 60 s
    rolling = judge(trajectory(np.full(steps + 1, 0.02), -0.35), 0.02, 0.1, 10.0, 400)
    assert rolling["held"] and not rolling["fell"]
    assert abs(rolling["drift_wheel_rate"] - 0.35) < 1e-12
    assert abs(rolling["drift_wheel_angle"] - 0.35 * 60) < 1e-9  # over a metre at r = 0.055 m
    assert rolling["return"] == -3000 and rolling["trial_return"] == -400
    falling = judge(trajectory(np.linspace(-0.4, -3.0, steps + 1), 0.0), 0.02, 0.1, 10.0, 400)
    assert falling["fell"] and not falling["held"]
    wobbly = np.full(steps + 1, 0.02)
    wobbly[2000] = 0.2  # out of the band once, after 10 s: not held, not fallen
    assert not judge(trajectory(wobbly, 0.0), 0.02, 0.1, 10.0, 400)["held"]
    settling = np.full(steps + 1, 0.02)
    settling[:400] = 0.3  # outside the band only in the first 10 s: held
    assert judge(trajectory(settling, 0.0), 0.02, 0.1, 10.0, 400)["held"]
    spun = np.full(steps + 1, 2 * np.pi + 0.02)
    spun[:300] = np.linspace(0.02, 2 * np.pi + 0.02, 300)  # over and round again in 6 s, then upright
    spin = judge(trajectory(spun, 0.0), 0.02, 0.1, 10.0, 400)
    assert spin["fell"] and not spin["held"]  # its wrapped angle is in the band after 10 s: still a fall


@pytest.mark.learning
def test_the_observer_lqr_holds_the_realistic_plant_for_a_minute() -> None:
    trained = load_config(TrainAcConfig, CONFIGS / "mbac-link-wheel.toml")
    plant = load_config(TrainAcConfig, None, plant_file_overrides(REALISTIC)).plant
    lqr = ObserverLqrPolicy.design(trained, plant)
    assert lqr.delay == 1 and lqr.gain.shape == (4,)  # alpha, alpha_dot, beta_dot and the input on its way
    env = env_for(trained, plant, horizon=60.0)
    for seed in range(3):
        states = rollout(lqr, env, np.array(trained.trial.start_state), seed).states
        assert states.shape == (3001, 4)
        assert np.all(np.abs(states[500:, 0]) < 0.1)  # inside the band after 10 s
    ideal = rollout(ObserverLqrPolicy.design(trained, PlantConfig()), env_for(trained, horizon=60.0),
                    np.array(trained.trial.start_state))
    assert abs(ideal.states[-1, 3]) < 1e-3  # no drift on the ideal plant


@pytest.mark.learning
def test_evaluate_over_a_minute_on_drawn_plants(runs_dir: Path) -> None:
    trained = in_process(runs_dir, "train-ac", "--config", CONFIGS / "ac-link.toml", "--set", "trials=5")
    assert trained.returncode == 0, trained.stderr
    result = in_process(runs_dir, "evaluate", "latest", "--horizon", "60", "--plant", REALISTIC,
                        "--plant-draws", "2", "--set", "random_starts=1")
    assert result.returncode == 0, result.stderr
    (evaluation,) = run_dirs(runs_dir, "evaluate")
    summary = json.loads((evaluation / "summary.json").read_text())
    assert summary["horizon"] == 60.0 and summary["draws"] == 2 and summary["rollouts"] == 4
    assert summary["policy_fell_fraction"] == 1.0 and summary["policy_held_fraction"] == 0.0  # 5 trials: it falls
    assert summary["lqr_held_fraction"] == 1.0 and summary["lqr_fell_fraction"] == 0.0
    assert summary["worst_return_ratio"] >= summary["median_return_ratio"] > 1.0
    rows = summary["table"]
    assert {row["draw"] for row in rows} == {0, 1}
    assert rows[0]["lqr_return"] != rows[2]["lqr_return"]  # another draw, another plant
    config = json.loads((evaluation / "config.json").read_text())
    assert config["plant"]["input_delay"] == 0.02 and config["plant_draws"] == 2
    with h5py.File(evaluation / "rollouts.h5") as handle:
        assert handle["lqr/states"].shape == (2, 3001, 4)  # the first draw's rollouts, a minute each
    refused = in_process(runs_dir, "evaluate", "latest", "--plant", CONFIGS / "ac-link.toml")
    assert refused.returncode == 2 and "has no [plant] table" in refused.stderr
    # the results files' summary over seeds, one line per seed (benchmarks/summarise_evaluations.py)
    from benchmarks.summarise_evaluations import figure_line, groups, per_seed_line

    from segctl.stats import describe

    ((record,),) = groups(runs_dir).values()
    first = json.loads((run_dirs(runs_dir, "train-ac")[0] / "summary.json").read_text())["first_balanced_trial"]
    assert per_seed_line(record) == (f"{record['seed']} {'never' if first is None else first} 0.0 "
                                     f"{round(summary['median_return_ratio'], 3)} "
                                     f"{round(summary['policy_drift_wheel_rate'], 3)} -")  # ac-link: no design
    assert figure_line("first_balanced_trial", describe([3.0]), 2).endswith("(1 of 2 seeds balanced)")
    assert figure_line("first_balanced_trial", describe([]), 2) == "first_balanced_trial: none (0 of 2 seeds)"


def test_the_reference_return_on_an_imperfect_plant_is_the_observer_lqrs() -> None:
    """train-ac's and a sweep's return ratio divide by `lqr_return`: on the realistic link-only plant the plain
    LQR falls (a return of thousands), so the reference is the LQR through its Kalman filter, as `segctl
    evaluate` compares, which balances; on the ideal plant it stays the plain LQR's (segway-model.md: -9.8)."""
    from segctl.rl.policies.policy import lqr_baseline, lqr_return

    realistic = load_config(TrainAcConfig, CONFIGS / "mbac-link-memory-realistic.toml")
    start = np.array(realistic.trial.start_state)
    plain = rollout(lqr_baseline(realistic), env_for(realistic), start, 0)
    assert plain.total_reward < -1000 and np.abs(plain.states[:, 0]).max() > np.pi / 2  # it fell
    observer = rollout(ObserverLqrPolicy.design(realistic, realistic.plant), env_for(realistic), start, 0)
    assert lqr_return(realistic) == observer.total_reward > -100
    ideal = load_config(TrainAcConfig, CONFIGS / "mbac-link-memory.toml")
    assert lqr_return(ideal) == pytest.approx(-9.78, abs=0.05)
