"""`segctl evaluate <train-ac run>`: greedy rollouts against the saturated discrete LQR (segctl/evaluation.py),
written to the run: a row per rollout in metrics.jsonl, the first draw's trajectories in rollouts.h5,
the figures over every start and draw in summary.json. A train-sae run is evaluated on `--data`.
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
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.files import path_exists, write_h5_atomic, write_npy_atomic
from segctl.progress import progress_bar
from segctl.rl.policies.mlp import MLP_POLICY_FILE, load_mlp_policy
from segctl.rl.policies.policy import Policy, load_policy
from segctl.run_inputs import data_file, require_completed, usable_run
from segctl.runner import Context, Plan
from segctl.runs import Run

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
    with progress_bar("evaluate", config.plant_draws * (config.random_starts + 1)) as advance:
        def on_row(row: dict[str, Any]) -> None:
            run.log_metrics(row)
            outcome = "held" if row["policy_held"] else "fell" if row["policy_fell"] else "left the band"
            advance(status=f"draw {row['draw'] + 1}: {outcome}")

        evaluation = evaluate_policy(config, trained, policy, on_row)

    def fill(handle: Any) -> None:
        handle.attrs["starts"] = evaluation.starts
        handle.attrs["sample_time"] = trained.trial.sample_time
        for name, trajectories in evaluation.first_draw.items():
            group = handle.create_group(name)
            group.create_dataset("states", data=np.stack([t.states for t in trajectories]))
            group.create_dataset("inputs", data=np.stack([t.inputs for t in trajectories]))
            group.create_dataset("rewards", data=np.stack([t.rewards for t in trajectories]))
            group["states"].attrs["columns"] = ["alpha", "beta", "alpha_dot", "beta_dot"]

    write_h5_atomic(run.artifact("rollouts.h5"), fill)
    return evaluation_summary(evaluation.rows, evaluation.horizon)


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
