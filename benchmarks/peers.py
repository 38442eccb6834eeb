"""Deep-RL peers for benchmarks/compare.py: Stable-Baselines3 and sb3-contrib on segctl/Segway-v1.

Each peer is built with rl-baselines3-zoo's settings for the nearest task the zoo tunes (the
inverted pendulum, Pendulum-v1 / -v0), except where stated; gamma is always the task's own.
Greedy evaluations go through segctl's one rollout path (`segctl.rl.policies.policy.rollout`) with the
peer's deterministic action (`model.predict(..., deterministic=True)`).

A long run saves itself (model, replay buffer, evaluations) every `checkpoint_seconds` at a trial
boundary and continues from there when started again: a killed benchmark loses at most that much.
A resumed run is not bit for bit an uninterrupted one (the libraries reseed nothing on load);
its result says `resumed`.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

from segctl.config import TrainAcConfig
from segctl.rl.kernel.actor_critic import balanced
from segctl.rl.policies.policy import rollout
from segctl.segway.reward import observe, observed_indices

SAC_REPLAY_RATIO = 4
"""Gradient steps per environment step of `sb3-sac-hr`; see PEER_SETTINGS."""

PEER_SETTINGS = {
    "sb3-sac": "SAC, MlpPolicy [256, 256] ReLU, lr 3e-4, buffer 1e6, batch 256, tau 0.005, learning_starts 1000, "
               "train_freq 1, gradient_steps 1, auto entropy (SB3's defaults, which the zoo keeps for most "
               "continuous-control tasks)",
    "sb3-sac-hr": f"SAC as sb3-sac with gradient_steps {SAC_REPLAY_RATIO} per environment step (replay ratio "
                  f"{SAC_REPLAY_RATIO}, the direction of DroQ and REDQ, which use 20 with dropout or ensembles): the "
                  "highest ratio whose budget fits this table's CPU time (each step costs about 4x sb3-sac's)",
    "sb3-crossq": "CrossQ (sb3-contrib), the zoo's Pendulum-v1 entry: policy_delay 2, net_arch [256, 256] for actor "
                  "and critic (Batch Renorm, no target network); sb3-contrib's defaults otherwise: lr 1e-3, buffer "
                  "1e6, batch 256, learning_starts 100, train_freq 1, auto entropy",
    "sb3-tqc": "TQC (sb3-contrib), the zoo's Pendulum-v0 entry: lr 1e-3, gSDE, train_freq 64, gradient_steps 64, "
               "log_std_init -2, net_arch [64, 64]; sb3-contrib's defaults otherwise: buffer 1e6, batch 256, "
               "learning_starts 100, 5 critics of 25 quantiles, 2 dropped per net",
    "sb3-ppo": "PPO, MlpPolicy [64, 64] Tanh, lr 3e-4, n_steps 2048, batch 64, 10 epochs, gae 0.95, clip 0.2 "
               "(zoo defaults)",
}
PEERS = tuple(PEER_SETTINGS)


def build_model(method: str, env: Any, gamma: float, seed: int) -> Any:
    """The peer's model on `env`, with the settings of PEER_SETTINGS."""
    common = {"gamma": gamma, "seed": seed, "device": "cpu"}
    if method in ("sb3-sac", "sb3-sac-hr"):
        from stable_baselines3 import SAC

        steps = SAC_REPLAY_RATIO if method == "sb3-sac-hr" else 1
        return SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000, batch_size=256, tau=0.005,
                   learning_starts=1000, train_freq=1, gradient_steps=steps, **common)
    if method == "sb3-crossq":
        from sb3_contrib import CrossQ

        return CrossQ("MlpPolicy", env, policy_delay=2, policy_kwargs={"net_arch": [256, 256]}, **common)
    if method == "sb3-tqc":
        from sb3_contrib import TQC

        return TQC("MlpPolicy", env, learning_rate=1e-3, use_sde=True, train_freq=64, gradient_steps=64,
                   policy_kwargs={"log_std_init": -2, "net_arch": [64, 64]}, **common)
    if method == "sb3-ppo":
        from stable_baselines3 import PPO

        return PPO("MlpPolicy", env, learning_rate=3e-4, n_steps=2048, batch_size=64, n_epochs=10,
                   gae_lambda=0.95, clip_range=0.2, **common)
    raise ValueError(f"unknown peer {method!r}; choose from {list(PEERS)}")


def model_class(method: str) -> Any:
    if method in ("sb3-sac", "sb3-sac-hr"):
        from stable_baselines3 import SAC

        return SAC
    if method == "sb3-ppo":
        from stable_baselines3 import PPO

        return PPO
    import sb3_contrib

    return {"sb3-crossq": sb3_contrib.CrossQ, "sb3-tqc": sb3_contrib.TQC}[method]


@dataclass
class PredictPolicy:
    """The peer's deterministic action as a segctl Policy: u = u_max * predict(observed variables)."""

    model: Any
    indices: np.ndarray
    u_max: float

    def input(self, state: np.ndarray) -> float:
        observation = np.empty(len(self.indices))
        observe(np.asarray(state, dtype=np.float64), self.indices, observation)
        action, _ = self.model.predict(observation, deterministic=True)
        return float(self.u_max * np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))


class Checkpoints:
    """Numbered checkpoint folders and a `current` file naming the newest complete one."""

    def __init__(self, folder: Path):
        self.folder = folder

    def latest(self) -> tuple[Path, dict[str, Any]] | None:
        pointer = self.folder / "current"
        if not pointer.exists():
            return None
        try:
            name = pointer.read_text().strip()
            state = json.loads((self.folder / name / "state.json").read_text())
        except (OSError, ValueError):
            return None
        return self.folder / name, state

    def save(self, model: Any, state: dict[str, Any]) -> None:
        target = self.folder / f"at-{state['timesteps']}"
        shutil.rmtree(target, ignore_errors=True)
        target.mkdir(parents=True)
        model.save(target / "model.zip")
        if hasattr(model, "save_replay_buffer"):
            model.save_replay_buffer(target / "replay.pkl")
        (target / "state.json").write_text(json.dumps(state))
        previous = self.latest()
        pointer = self.folder / "current.tmp"
        pointer.write_text(target.name)
        os.replace(pointer, self.folder / "current")
        if previous and previous[0] != target:
            shutil.rmtree(previous[0], ignore_errors=True)

    def clear(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def run_peer(method: str, config: TrainAcConfig, env_factory: Callable[[], Any], evaluation_env: Any, seed: int,
             budget_trials: int, stop_after: int, checkpoint_folder: Path | None,
             checkpoint_seconds: float = 300.0) -> tuple[dict[str, Any], Any]:
    """Train a peer for up to `budget_trials` trials; a greedy evaluation after every trial.

    Ends early once the last `stop_after` evaluations all balanced (0: never). Returns the
    result record and the model.
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    torch.set_num_threads(1)
    env = env_factory()
    steps_per_trial = round(config.trial.duration / config.trial.sample_time)
    total_steps = budget_trials * steps_per_trial
    start = np.array(config.trial.start_state)
    u_max = config.segway.max_input
    checkpoints = Checkpoints(checkpoint_folder) if checkpoint_folder else None
    saved = checkpoints.latest() if checkpoints else None
    if saved:
        folder, state = saved
        model = model_class(method).load(folder / "model.zip", env=env, device="cpu")
        if (folder / "replay.pkl").exists():
            model.load_replay_buffer(folder / "replay.pkl")
        evaluations = [tuple(e) for e in state["evaluations"]]
        clock = {"wall": float(state["wall"]), "cpu": float(state["cpu"])}
    else:
        model = build_model(method, env, config.learning.discount, seed)
        evaluations, clock = [], {"wall": 0.0, "cpu": 0.0}
    clock.update(since=time.perf_counter(), cpu_since=time.process_time(), saved=time.perf_counter())
    # a logger that writes nothing: SB3's default makes an empty tempdir/SB3-<date> folder at every learn()
    model.set_logger(Logger(None, []))
    policy = PredictPolicy(model, observed_indices(config.observed), u_max)

    def stopped() -> bool:
        return stop_after > 0 and len(evaluations) >= stop_after and all(e[1] for e in evaluations[-stop_after:])

    class GreedyEvaluation(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % steps_per_trial:
                return True
            tick(clock)
            trajectory = rollout(policy, evaluation_env, start)
            is_balanced = balanced(trajectory.states, config.trial.sample_time, config.balance.window,
                                   config.balance.threshold)
            evaluations.append((self.num_timesteps // steps_per_trial, is_balanced, trajectory.total_reward,
                                clock["wall"], self.num_timesteps))
            now = time.perf_counter()
            if checkpoints and now - clock["saved"] > checkpoint_seconds and not stopped():
                checkpoints.save(model, {"timesteps": self.num_timesteps, "evaluations": evaluations,
                                         "wall": clock["wall"], "cpu": clock["cpu"]})
                clock["saved"] = time.perf_counter()
            clock.update(since=time.perf_counter(), cpu_since=time.process_time())
            return not stopped()

    remaining = total_steps - model.num_timesteps
    if remaining > 0 and not stopped():
        model.learn(total_timesteps=remaining, callback=GreedyEvaluation(), reset_num_timesteps=not saved)
    tick(clock)
    trials = model.num_timesteps // steps_per_trial
    result = {"evaluations": evaluations, "wall_seconds": clock["wall"], "cpu_seconds": clock["cpu"], "trials": trials,
              "steps": int(model.num_timesteps), "resumed": bool(saved)}
    return result, model


def tick(clock: dict[str, float]) -> None:
    """Add the wall-clock and CPU seconds since the last tick (greedy evaluations are not counted)."""
    clock["wall"] += time.perf_counter() - clock["since"]
    clock["cpu"] += time.process_time() - clock["cpu_since"]


def export_actor(model: Any, method: str, observed: list[str], u_max: float) -> Any:
    """The peer's deterministic actor as plain arrays (segctl.rl.policies.mlp.MlpPolicy), or None.

    Only where the plain network reproduces `predict` (checked on random observations): SAC's and
    TQC's actor without gSDE's clipped mean, PPO's; CrossQ's Batch Renorm layers are not exported.
    """
    import torch

    from segctl.rl.policies.mlp import MlpPolicy

    if method == "sb3-ppo":
        network, head = model.policy.mlp_extractor.policy_net, model.policy.action_net
        activation, output = "tanh", "clip"
    elif method in ("sb3-sac", "sb3-sac-hr", "sb3-tqc"):
        network, head = model.policy.actor.latent_pi, model.policy.actor.mu
        activation, output = "relu", "tanh"
    else:
        return None
    if not isinstance(head, torch.nn.Linear):
        return None
    linears = [m for m in network if isinstance(m, torch.nn.Linear)] + [head]
    layers = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears]
    actor = MlpPolicy(layers, activation, output, tuple(observed), u_max, {"library": "stable-baselines3",
                                                                          "algorithm": method})
    rng = np.random.default_rng(0)
    predict = PredictPolicy(model, observed_indices(observed), u_max)
    for _ in range(20):
        state = rng.normal(0.0, [0.3, 1.0, 2.0, 2.0])
        if abs(actor.input(state) - predict.input(state)) > 1e-4 * u_max:
            return None
    return actor
