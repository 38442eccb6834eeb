"""`segctl evaluate <train-ac run>`: greedy rollouts against the saturated discrete LQR.

From each start (the thesis start and the random ones) on each plant draw (`--plant`, `--plant-draws`;
one ideal plant by default), over `--horizon` seconds: the policy and the LQR on the same plant, the
same sensor noise and the same start. On an imperfect plant the LQR acts on what the policy sees,
through a steady-state Kalman filter (rl/policies/policy.py: ObserverLqrPolicy). Each rollout is judged on the
true state: its return (and over the training trial's length), held (inside the balance band
throughout after `hold_after` seconds), fell (|alpha| past pi/2) and the drift at the end.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from segctl.config import (
    EvaluateConfig,
    SaeConfig,
    SaeEvaluateConfig,
    TrainAcConfig,
    load_config,
    validate_config,
)
from segctl.data import training_states
from segctl.errors import InputError
from segctl.files import path_exists, write_h5_atomic, write_npy_atomic
from segctl.progress import progress_bar
from segctl.rl.kernel.actor_critic import balanced
from segctl.rl.policies.mlp import MLP_POLICY_FILE, load_mlp_policy
from segctl.rl.policies.policy import (
    ObserverLqrPolicy,
    Policy,
    Trajectory,
    env_for,
    load_policy,
    lqr_baseline,
    rollout,
)
from segctl.run_inputs import data_file, require_completed, usable_run
from segctl.runner import Context, Plan
from segctl.runs import Run
from segctl.segway.angles import wrap_angle
from segctl.segway.env import SegwayEnv

if TYPE_CHECKING:
    from segctl.sae.model import StackedAutoencoder


def prepare(
    context: Context,
    reference: str,
    data: str | None = None,
    config_path: Path | None = None,
    overrides: list[str] | None = None,
    seed: int | None = None,
) -> Plan:
    """Evaluate a train-ac policy, or a train-sae model on `data`: every input loaded before a run exists."""
    target = usable_run(context.root, reference, ("train-ac", "train-sae") if reference != "latest" else "train-ac")
    require_completed(target)
    if target.command == "train-sae":
        if data is None:
            raise InputError("evaluating a train-sae run needs --data <collect run>")
        config = load_config(SaeEvaluateConfig, config_path, overrides, seed)
        data_path, data_parent = data_file(context.root, data)
        model, states, train_states = load_inputs(target, data_path, context.memory_budget)
        function = partial(run_evaluate_sae, model=model, states=states, train_states=train_states)
        return Plan("evaluate", config, function, parents=[target.id] + ([data_parent] if data_parent else []))
    if data is not None:
        raise InputError(f"--data is for evaluating a train-sae run; {target.id} is a train-ac run")
    config = load_config(EvaluateConfig, config_path, overrides, seed)
    trained, policy = load_trained(target)
    return Plan("evaluate", config, partial(run_evaluate_policy, trained=trained, policy=policy), parents=[target.id])


def evaluation_starts(config: EvaluateConfig, thesis_start: list[float]) -> np.ndarray:
    """The thesis start state, then `random_starts` seeded ones with |alpha| <= max_start_angle."""
    rng = np.random.default_rng(config.seed)
    starts = [np.array(thesis_start)]
    for alpha in rng.uniform(-config.max_start_angle, config.max_start_angle, config.random_starts):
        starts.append(np.array([alpha, 0.0, 0.0, 0.0]))
    return np.array(starts)


def compare_policies(
    policies: dict[str, Policy], env: SegwayEnv, starts: np.ndarray, seed: int | None = None
) -> dict[str, list[Trajectory]]:
    """Every policy from every start, through the one rollout path (each start on the plant `seed` draws)."""
    return {name: [rollout(policy, env, start, seed) for start in starts] for name, policy in policies.items()}


def draw_seed(config: EvaluateConfig, draw: int) -> int | None:
    """The seed of plant draw `draw`: the same for every start and every policy, so all meet one plant."""
    if config.plant.ideal:
        return None
    return int(np.random.SeedSequence([config.seed, draw]).generate_state(1)[0])


def judge(trajectory: Trajectory, sample_time: float, threshold: float, hold_after: float, trial_steps: int
          ) -> dict[str, Any]:
    """A rollout on the true state: return (and over the training trial), held, fell, drift at the end."""
    alphas = np.abs(wrap_angle(trajectory.states[:, 0]))
    after = min(int(round(hold_after / sample_time)), len(alphas) - 1)
    last_second = max(1, int(round(1.0 / sample_time)))
    return {
        "return": trajectory.total_reward,
        "trial_return": float(np.sum(trajectory.rewards[:trial_steps])),
        "held": bool(np.all(alphas[after:] < threshold)),
        "fell": bool(np.any(alphas > np.pi / 2)),
        "drift_wheel_rate": float(abs(np.mean(trajectory.states[-last_second:, 3]))),
        "drift_wheel_angle": float(abs(trajectory.states[-1, 1])),
    }


def load_trained(policy_run: Run) -> tuple[TrainAcConfig, Policy]:
    """The config and the policy of a train-ac run (InputError if either is unusable).

    The policy is segctl's RBF actor (policy.npz) or a peer's exported network
    (policy-mlp.npz, written by benchmarks/compare.py); both go through one rollout path.
    """
    config = validate_config(TrainAcConfig, policy_run.config())
    if not policy_run.artifact("policy.npz").exists() and policy_run.artifact(MLP_POLICY_FILE).exists():
        return config, load_mlp_policy(policy_run.artifact(MLP_POLICY_FILE))
    return config, load_policy(policy_run.artifact("policy.npz"))


def run_evaluate_policy(config: EvaluateConfig, run: Run, trained: TrainAcConfig, policy: Policy) -> dict[str, Any]:
    sample_time = trained.trial.sample_time
    horizon = config.horizon if config.horizon is not None else trained.trial.duration
    env = env_for(trained, config.plant, horizon)
    lqr = lqr_baseline(trained, config.lqr_beta_weight) if config.plant.ideal else ObserverLqrPolicy.design(
        trained, config.plant, config.lqr_beta_weight)
    starts = evaluation_starts(config, trained.trial.start_state)
    trial_steps = int(round(trained.trial.duration / sample_time))
    window, threshold = trained.balance.window, trained.balance.threshold
    rows: list[dict[str, Any]] = []
    kept: dict[str, list[Trajectory]] = {"policy": [], "lqr": []}  # draw 0's rollouts, for rollouts.h5
    with progress_bar("evaluate", config.plant_draws * len(starts)) as advance:
        for draw in range(config.plant_draws):
            results = compare_policies({"policy": policy, "lqr": lqr}, env, starts, draw_seed(config, draw))
            for i, start in enumerate(starts):
                row: dict[str, Any] = {"draw": draw, "start_alpha": float(start[0]), "thesis_start": i == 0}
                for name, trajectories in results.items():
                    trajectory = trajectories[i]
                    for key, value in judge(trajectory, sample_time, threshold, config.hold_after, trial_steps).items():
                        row[f"{name}_{key}"] = value
                    row[f"{name}_balanced"] = balanced(trajectory.states[:trial_steps + 1], sample_time, window,
                                                       threshold)
                lqr_return = row["lqr_return"]
                row["return_ratio"] = row["policy_return"] / lqr_return if lqr_return else None
                rows.append(row)
                run.log_metrics(row)
                advance(status=f"draw {draw + 1}: {'held' if row['policy_held'] else 'fell' if row['policy_fell'] else 'left the band'}")
            if draw == 0:
                kept = results

    def fill(handle: Any) -> None:
        handle.attrs["starts"] = starts
        handle.attrs["sample_time"] = sample_time
        for name, trajectories in kept.items():
            group = handle.create_group(name)
            group.create_dataset("states", data=np.stack([t.states for t in trajectories]))
            group.create_dataset("inputs", data=np.stack([t.inputs for t in trajectories]))
            group.create_dataset("rewards", data=np.stack([t.rewards for t in trajectories]))
            group["states"].attrs["columns"] = ["alpha", "beta", "alpha_dot", "beta_dot"]

    write_h5_atomic(run.artifact("rollouts.h5"), fill)
    return evaluation_summary(rows, horizon)


def evaluation_summary(rows: list[dict[str, Any]], horizon: float) -> dict[str, Any]:
    """summary.json: the thesis start's figures (first draw), then over every start and draw: held and fell
    fractions, the return ratio's median and worst, the drift; a sweep can optimise any of them."""
    first = rows[0]
    ratios = [r["return_ratio"] for r in rows if r["return_ratio"] is not None]
    summary: dict[str, Any] = {
        "horizon": horizon,
        "success_rate": float(np.mean([r["policy_balanced"] for r in rows])),
        "lqr_success_rate": float(np.mean([r["lqr_balanced"] for r in rows])),
        "policy_return": first["policy_return"],
        "lqr_return": first["lqr_return"],
        "return_ratio": first["return_ratio"],
        "trial_return_ratio": first["policy_trial_return"] / first["lqr_trial_return"] if first["lqr_trial_return"] else None,
        "starts": len({r["start_alpha"] for r in rows}),
        "draws": len({r["draw"] for r in rows}),
        "rollouts": len(rows),
        "median_return_ratio": float(np.median(ratios)) if ratios else None,
        "worst_return_ratio": float(np.max(ratios)) if ratios else None,
        "table": rows,
    }
    for name in ("policy", "lqr"):
        summary[f"{name}_held_fraction"] = float(np.mean([r[f"{name}_held"] for r in rows]))
        summary[f"{name}_fell_fraction"] = float(np.mean([r[f"{name}_fell"] for r in rows]))
        summary[f"{name}_drift_wheel_rate"] = float(np.median([r[f"{name}_drift_wheel_rate"] for r in rows]))
        summary[f"{name}_drift_wheel_angle"] = float(np.median([r[f"{name}_drift_wheel_angle"] for r in rows]))
    return summary


def load_inputs(model_run: Run, data_path: Path, max_bytes: float) -> tuple[StackedAutoencoder, np.ndarray, np.ndarray]:
    """A train-sae run's model, the data to evaluate on and the model's training data (InputError if unusable)."""
    from segctl.sae.model import load_model  # torch: only for a train-sae run

    model, description = load_model(model_run.path)
    sae_config = validate_config(SaeConfig, model_run.config())
    return model, training_states(data_path, None, max_bytes), _training_states_of(model_run, description, sae_config, max_bytes)


def run_evaluate_sae(
    config: SaeEvaluateConfig, run: Run, model: StackedAutoencoder, states: np.ndarray, train_states: np.ndarray
) -> dict[str, Any]:
    """`segctl evaluate <train-sae run> --data <collect run>`: reconstruction on other data (Section 4.2)
    and what the code keeps of each physical variable (probe R^2), beside PCA-3."""
    from segctl.sae.metrics import Pca, Standardiser, probe_r2, reconstruction_summary

    standardiser = Standardiser.fit(train_states)
    pca = Pca.fit(train_states)
    figures = reconstruction_summary(model, pca, states, standardiser, "data")
    codes = model.encode(states)
    train_codes = model.encode(train_states)
    summary: dict[str, Any] = {
        "mse": figures["data_mse"],
        "pca3_mse": figures["pca3_data_mse"],
        "per_variable": figures["data_per_variable"],
        "pca3_per_variable": figures["pca3_data_per_variable"],
        "probe_r2": probe_r2(train_codes, train_states, codes, states, config.probe_degree),
        "samples": len(states),
    }
    write_npy_atomic(run.artifact("codes.npy"), codes)
    write_npy_atomic(run.artifact("reconstruction.npy"), model.reconstruct(states))
    run.log_metrics({"mse": summary["mse"], "pca3_mse": summary["pca3_mse"], **{f"probe_r2_{k}": v for k, v in summary["probe_r2"].items()}})
    return summary


def _training_states_of(model_run: Run, description: dict[str, Any], config: SaeConfig, max_bytes: float) -> np.ndarray:
    """The data the model was trained on (recorded in model.json), for the baseline and the probe."""
    path = description.get("training_data")
    if not isinstance(path, str) or not path_exists(Path(path)):
        raise InputError(f"the training data of {model_run.id} ({str(path)[:200]}) is gone: the PCA baseline and probe need it")
    return training_states(Path(path), config.max_samples, max_bytes)
