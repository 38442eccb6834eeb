"""`segctl evaluate <train-ac run>`: greedy rollouts against the saturated discrete LQR."""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from segctl.commands.common import data_file, require_completed, usable_run
from segctl.config import (
    EvaluateConfig,
    SaeEvaluateConfig,
    TrainAcConfig,
    load_config,
    validate_config,
)
from segctl.errors import InputError
from segctl.files import write_h5_atomic
from segctl.rl.actor_critic import balanced
from segctl.rl.mlp_policy import MLP_POLICY_FILE, load_mlp_policy
from segctl.rl.policy import (
    Policy,
    Trajectory,
    env_for,
    load_policy,
    lqr_baseline,
    rollout,
)
from segctl.runner import Context, Plan
from segctl.runs import Run
from segctl.segway.env import SegwayEnv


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
        from segctl.commands.evaluate_sae import load_inputs, run_evaluate_sae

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
    policies: dict[str, Policy], env: SegwayEnv, starts: np.ndarray
) -> dict[str, list[Trajectory]]:
    """Every policy from every start, through the one rollout path."""
    return {name: [rollout(policy, env, start) for start in starts] for name, policy in policies.items()}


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
    env = env_for(trained)
    lqr = lqr_baseline(trained, config.lqr_beta_weight)
    starts = evaluation_starts(config, trained.trial.start_state)
    results = compare_policies({"policy": policy, "lqr": lqr}, env, starts)
    window, threshold = trained.balance.window, trained.balance.threshold
    rows = []
    for i, start in enumerate(starts):
        row: dict[str, Any] = {"start_alpha": float(start[0]), "thesis_start": i == 0}
        for name, trajectories in results.items():
            trajectory = trajectories[i]
            row[f"{name}_return"] = trajectory.total_reward
            row[f"{name}_balanced"] = balanced(trajectory.states, trained.trial.sample_time, window, threshold)
        rows.append(row)
        run.log_metrics(row)

    def fill(handle: Any) -> None:
        handle.attrs["starts"] = starts
        for name, trajectories in results.items():
            group = handle.create_group(name)
            group.create_dataset("states", data=np.stack([t.states for t in trajectories]))
            group.create_dataset("inputs", data=np.stack([t.inputs for t in trajectories]))
            group.create_dataset("rewards", data=np.stack([t.rewards for t in trajectories]))
            group["states"].attrs["columns"] = ["alpha", "beta", "alpha_dot", "beta_dot"]

    write_h5_atomic(run.artifact("rollouts.h5"), fill)
    policy_return, lqr_return = rows[0]["policy_return"], rows[0]["lqr_return"]
    return {
        "success_rate": float(np.mean([r["policy_balanced"] for r in rows])),
        "lqr_success_rate": float(np.mean([r["lqr_balanced"] for r in rows])),
        "policy_return": policy_return,
        "lqr_return": lqr_return,
        "return_ratio": policy_return / lqr_return if lqr_return else None,
        "starts": len(rows),
        "table": rows,
    }
