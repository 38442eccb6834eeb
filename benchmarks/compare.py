"""Side by side on the same machine, in one run: segctl's actor-critic, Stable-Baselines3
SAC and PPO on `segctl/Segway-v0`, the saturated discrete LQR, and the thesis (quoted).

    .venv/bin/python benchmarks/compare.py --quick        # a few minutes
    .venv/bin/python benchmarks/compare.py --full         # the whole table (about an hour on 2 cores)
    pip install -e .[bench]                               # Stable-Baselines3, optional

Tasks are the thesis presets ac-link.toml and ac-link-wheel.toml: observed variables,
reward Q and P, start state, 8 s trials at 0.02 s. segctl's learners run from their own
presets of each task (SEGCTL_PRESETS: ac-, er-ac- and mlac-), which share all of that. Every method's greedy evaluation runs
through segctl's one rollout path (`segctl.rl.policy.rollout`), every `eval_every` trials
(episodes), and "balanced" is train-ac's definition. Writes results.json, results.md and
learning-curve PNGs (against trials and against wall-clock seconds) to --out.
SB3 hyper-parameters: rl-baselines3-zoo's defaults for continuous control (stated in
the table's notes); an SB3 actor is exported to policy-mlp.npz in a train-ac run, which
`segctl evaluate` evaluates like segctl's own policies.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segctl.commands.evaluate import env_for, lqr_baseline  # noqa: E402
from segctl.config import TrainAcConfig, read_toml, validate_config  # noqa: E402
from segctl.rl.actor_critic import balanced, first_balanced_index  # noqa: E402
from segctl.rl.policy import rollout  # noqa: E402
from segctl.rl.training import Trainer, learner_settings  # noqa: E402

TASKS = {"link": "ac-link.toml", "link-wheel": "ac-link-wheel.toml"}
SEGCTL_PRESETS = {  # method -> task -> preset; every preset of a task shares its reward, start and trial
    "segctl": TASKS,
    "segctl-er-ac": {"link": "er-ac-link.toml", "link-wheel": "er-ac-link-wheel.toml"},
    "segctl-mlac": {"link": "mlac-link.toml", "link-wheel": "mlac-link-wheel.toml"},
}
THESIS = {  # quoted from the thesis, not rerun: first balanced trial and seconds per trial
    "link": {"trials_to_balance": 80, "ms_per_trial": 703.0},
    "link-wheel": {"trials_to_balance": 400, "ms_per_trial": 4452.0},
}
SB3_SETTINGS = {
    "sac": "SAC, MlpPolicy [256, 256] ReLU, lr 3e-4, buffer 1e6, batch 256, tau 0.005, gamma 0.97 (the task's), "
           "learning_starts 1000, train_freq 1, auto entropy (zoo defaults for continuous control)",
    "ppo": "PPO, MlpPolicy [64, 64] Tanh, lr 3e-4, n_steps 2048, batch 64, 10 epochs, gamma 0.97, gae 0.95, clip 0.2 "
           "(zoo defaults)",
}
SCALES = {
    "quick": {"seeds": 2, "sac_steps": {"link": 8000, "link-wheel": 8000}, "ppo_steps": {"link": 16000, "link-wheel": 16000},
              "ac_trials": {"link": 200, "link-wheel": 800}},
    "full": {"seeds": 3, "sac_steps": {"link": 60000, "link-wheel": 80000},
             "ppo_steps": {"link": 200000, "link-wheel": 320000}, "ac_trials": {"link": 200, "link-wheel": 800}},
}


def task_config(task: str, trials: int | None = None, method: str = "segctl") -> TrainAcConfig:
    data = read_toml(REPO / "configs" / SEGCTL_PRESETS.get(method, TASKS)[task])
    if trials:
        data["trials"] = trials
    return validate_config(TrainAcConfig, data)


def first_balanced(evaluations: list[tuple[int, bool, float, float, int]]) -> tuple[int, float, int] | None:
    """(trial, seconds, steps) of the first evaluation from which all later ones balanced."""
    index = first_balanced_index([is_balanced for _, is_balanced, *_ in evaluations])
    if index is None:
        return None
    trial, _, _, seconds, steps = evaluations[index]
    return trial, seconds, steps


def peak_memory_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_segctl(task: str, seed: int, trials: int, method: str = "segctl") -> dict[str, Any]:
    config = task_config(task, trials, method).model_copy(update={"seed": seed})
    trainer = Trainer(config, learner_settings(config))
    steps_per_trial = trainer.settings.steps
    evaluations, wall = [], 0.0
    while trainer.trials_done < config.trials:
        started = time.perf_counter()
        record = trainer.next_trial()
        wall += time.perf_counter() - started
        if "greedy_return" in record:
            evaluations.append((record["trial"], record["greedy_balanced"], record["greedy_return"], wall,
                                record["trial"] * steps_per_trial))
    return {"evaluations": evaluations, "wall_seconds": wall, "trials": trainer.trials_done,
            "steps": trainer.trials_done * steps_per_trial, "peak_mb": peak_memory_mb()}


def make_peer_env(task: str):
    import gymnasium

    config = task_config(task)
    env = gymnasium.make("segctl/Segway-v0", observed=config.observed, state_weights=config.reward.state_weights,
                         input_weight=config.reward.input_weight, parameters=config.segway.model_dump())
    columns = [["alpha", "beta", "alpha_dot", "beta_dot"].index(name) for name in config.observed]
    low = env.observation_space.low[columns]
    high = env.observation_space.high[columns]
    space = gymnasium.spaces.Box(low, high, dtype=np.float64)
    return gymnasium.wrappers.TransformObservation(env, lambda obs: obs[columns], space)


def export_actor(model: Any, kind: str, observed: list[str], u_max: float) -> Any:
    """The SB3 deterministic actor as plain arrays (segctl.rl.mlp_policy.MlpPolicy)."""
    from segctl.rl.mlp_policy import MlpPolicy

    if kind == "sac":
        network = model.policy.actor.latent_pi
        head = model.policy.actor.mu
        activation, output = "relu", "tanh"
    else:
        network = model.policy.mlp_extractor.policy_net
        head = model.policy.action_net
        activation, output = "tanh", "clip"
    import torch

    linears = [m for m in network if isinstance(m, torch.nn.Linear)] + [head]
    layers = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears]
    return MlpPolicy(layers, activation, output, tuple(observed), u_max, {"library": "stable-baselines3", "algorithm": kind})


def run_sb3(task: str, seed: int, kind: str, total_steps: int, export_to: str | None = None) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    config = task_config(task)
    env = make_peer_env(task)
    evaluation_env = env_for(config)
    start = np.array(config.trial.start_state)
    u_max = config.segway.max_input
    if kind == "sac":
        model = SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=1_000_000, batch_size=256, tau=0.005,
                    gamma=config.learning.discount, learning_starts=1000, train_freq=1, seed=seed, device="cpu")
    else:
        model = PPO("MlpPolicy", env, learning_rate=3e-4, n_steps=2048, batch_size=64, n_epochs=10,
                    gamma=config.learning.discount, gae_lambda=0.95, clip_range=0.2, seed=seed, device="cpu")
    evaluations: list[tuple[int, bool, float, float, int]] = []
    clock = {"wall": 0.0, "since": time.perf_counter()}
    steps_per_trial = int(round(config.trial.duration / config.trial.sample_time))

    class GreedyEvaluation(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % (steps_per_trial * config.eval_every) == 0:
                clock["wall"] += time.perf_counter() - clock["since"]
                actor = export_actor(model, kind, config.observed, u_max)
                trajectory = rollout(actor, evaluation_env, start)
                is_balanced = balanced(trajectory.states, config.trial.sample_time, config.balance.window, config.balance.threshold)
                trials = self.num_timesteps // steps_per_trial
                evaluations.append((trials, is_balanced, trajectory.total_reward, clock["wall"], self.num_timesteps))
                clock["since"] = time.perf_counter()
            return True

    model.learn(total_timesteps=total_steps, callback=GreedyEvaluation())
    clock["wall"] += time.perf_counter() - clock["since"]
    result = {"evaluations": evaluations, "wall_seconds": clock["wall"], "trials": total_steps // steps_per_trial,
              "steps": total_steps, "peak_mb": peak_memory_mb()}
    if export_to:
        export_run(Path(export_to), task, export_actor(model, kind, config.observed, u_max), result, kind, seed)
    return result


def export_run(root: Path, task: str, actor: Any, result: dict[str, Any], kind: str, seed: int) -> None:
    """A train-ac run holding the peer's exported actor, for `segctl evaluate`."""
    from segctl.rl.mlp_policy import MLP_POLICY_FILE, save_mlp_policy
    from segctl.runs import claim_run

    config = task_config(task).model_copy(update={"seed": seed})
    run, lock = claim_run(root, "train-ac", config.model_dump(mode="json"), ["benchmarks/compare.py", kind, task], seed)
    save_mlp_policy(run.artifact(MLP_POLICY_FILE), actor)
    final = result["evaluations"][-1] if result["evaluations"] else None
    run.write_summary({"method": f"sb3-{kind}", "final_greedy_return": final[2] if final else None,
                       "trials": result["trials"], "first_balanced_trial": (first_balanced(result["evaluations"]) or [None])[0]})
    run.finish("completed")
    lock.release()


def lqr_return(task: str) -> float:
    config = task_config(task)
    return rollout(lqr_baseline(config), env_for(config), np.array(config.trial.start_state)).total_reward


def job(spec: tuple[str, str, int, int, str | None]) -> tuple[str, str, int, dict[str, Any]]:
    method, task, seed, budget, export_to = spec
    if method in SEGCTL_PRESETS:
        return method, task, seed, run_segctl(task, seed, budget, method)
    return method, task, seed, run_sb3(task, seed, method.removeprefix("sb3-"), budget, export_to)


def spec_key(spec: tuple[str, str, int, int, str | None]) -> tuple[str, str, int, int]:
    """What makes two jobs the same job: method, task, seed and budget."""
    method, task, seed, budget, _ = spec
    return method, task, seed, budget


def budgets_of(specs: list[tuple[str, str, int, int, str | None]]) -> dict[tuple[str, str], int]:
    return {(m, t): b for m, t, _, b, _ in specs}


def load_partial(path: Path) -> dict[tuple[str, str, int, int], tuple[str, str, int, dict[str, Any]]]:
    """Finished jobs of an earlier run (a torn last line, from a kill, is ignored)."""
    done = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
            key = tuple(entry["spec"])
            done[key] = tuple(entry["result"])
        except (ValueError, KeyError, TypeError):
            continue
    return done


def median_or_none(values: list[float | None]) -> float | None:
    numbers = [v for v in values if v is not None]
    return statistics.median(numbers) if numbers else None


def spread(values: list[float | None]) -> str:
    numbers = [v for v in values if v is not None]
    return f"{min(numbers):.4g}–{max(numbers):.4g}" if numbers else "–"


def summarise(results: list[tuple[str, str, int, dict[str, Any]]], lqr: dict[str, float]) -> list[dict[str, Any]]:
    rows = []
    for task in lqr:
        for method in dict.fromkeys(m for m, t, _, _ in results if t == task):
            runs = [r for m, t, _, r in results if m == method and t == task]
            firsts = [first_balanced(r["evaluations"]) for r in runs]
            finals = [r["evaluations"][-1][2] if r["evaluations"] else None for r in runs]
            rows.append({
                "task": task, "method": method, "seeds": len(runs),
                "balanced_seeds": sum(f is not None for f in firsts),
                "trials_to_balance": median_or_none([f[0] if f else None for f in firsts]),
                "trials_to_balance_spread": spread([f[0] if f else None for f in firsts]),
                "steps_to_balance": median_or_none([f[2] if f else None for f in firsts]),
                "seconds_to_balance": median_or_none([f[1] if f else None for f in firsts]),
                "seconds_to_balance_spread": spread([f[1] if f else None for f in firsts]),
                "final_greedy_return": median_or_none(finals),
                "return_ratio_to_lqr": (median_or_none(finals) or float("nan")) / lqr[task],
                "budget_trials": median_or_none([r["trials"] for r in runs]),
                "wall_seconds": median_or_none([r["wall_seconds"] for r in runs]),
                "ms_per_trial": median_or_none([1000 * r["wall_seconds"] / max(r["trials"], 1) for r in runs]),
                "us_per_step": median_or_none([1e6 * r["wall_seconds"] / max(r["steps"], 1) for r in runs]),
                "peak_mb": median_or_none([r["peak_mb"] for r in runs]),
            })
        rows.append({"task": task, "method": "lqr (reference)", "final_greedy_return": lqr[task], "return_ratio_to_lqr": 1.0})
        rows.append({"task": task, "method": "thesis (quoted)", **THESIS[task]})
    return rows


COLUMNS = ["task", "method", "seeds", "balanced_seeds", "trials_to_balance", "trials_to_balance_spread", "steps_to_balance",
           "seconds_to_balance", "seconds_to_balance_spread", "final_greedy_return", "return_ratio_to_lqr",
           "budget_trials", "wall_seconds", "ms_per_trial", "us_per_step", "peak_mb"]


def markdown(rows: list[dict[str, Any]], machine: dict[str, Any], scale: str) -> str:
    def cell(value: Any) -> str:
        if value is None:
            return "–"
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    lines = [f"# segctl vs Stable-Baselines3 on segctl/Segway-v0 ({scale})", "",
             f"Machine: {machine['cpu']}, {machine['cores']} cores, Python {machine['python']}.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(row.get(c)) for c in COLUMNS) + " |" for row in rows]
    lines += ["", "Medians over seeds; spreads are min–max. 'to balance': the first greedy evaluation from which every "
              "later one balanced (|alpha| < 0.1 rad over the last 2 s); a method that did not balance within its "
              "budget_trials has no 'to balance' figures, and its wall_seconds is a lower bound on its time to "
              "balance. Thesis rows are quoted, not rerun.", ""]
    lines += [f"- {name}: {text}" for name, text in SB3_SETTINGS.items()]
    return "\n".join(lines) + "\n"


def plot(results: list[tuple[str, str, int, dict[str, Any]]], out: Path, tasks: list[str]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for task in tasks:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        for method in dict.fromkeys(m for m, t, _, _ in results if t == task):
            for k, (m, t, _, r) in enumerate((x for x in results if x[0] == method and x[1] == task)):
                if not r["evaluations"]:
                    continue
                trials, _, returns, seconds, _ = zip(*r["evaluations"])
                colour = {"segctl": "tab:blue", "segctl-er-ac": "tab:purple", "segctl-mlac": "tab:red",
                          "sb3-sac": "tab:orange", "sb3-ppo": "tab:green"}[method]
                axes[0].plot(trials, returns, color=colour, alpha=0.7, label=method if k == 0 else None)
                axes[1].plot(seconds, returns, color=colour, alpha=0.7, label=method if k == 0 else None)
        for ax, label in ((axes[0], "trials (episodes)"), (axes[1], "wall-clock seconds")):
            ax.set_xlabel(label)
            ax.set_ylabel("greedy return")
            ax.set_yscale("symlog")
            ax.legend()
        axes[1].set_xscale("log")
        fig.suptitle(f"{task}: greedy return during learning")
        fig.tight_layout()
        name = f"curves-{task}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        names.append(name)
    return names


def machine_info() -> dict[str, Any]:
    import os

    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--seeds", type=int)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--methods", nargs="+", default=[*SEGCTL_PRESETS, "sb3-sac", "sb3-ppo"],
                        choices=[*SEGCTL_PRESETS, "sb3-sac", "sb3-ppo"])
    parser.add_argument("--sac-steps", type=int)
    parser.add_argument("--ppo-steps", type=int)
    parser.add_argument("--ac-trials", type=int)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--export-runs", type=Path, help="store SB3 actors as train-ac runs here (for segctl evaluate)")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "out")
    parser.add_argument("--fresh", action="store_true", help="forget the finished jobs in --out/partial.jsonl")
    args = parser.parse_args()
    scale = "full" if args.full else "quick"
    settings = SCALES[scale]
    overridden = any(v is not None for v in (args.seeds, args.sac_steps, args.ppo_steps, args.ac_trials))
    seeds = args.seeds or settings["seeds"]
    methods = list(args.methods)
    skipped = None
    if any(m.startswith("sb3") for m in methods):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            skipped = "Stable-Baselines3 is not installed (pip install -e .[bench]); SB3 rows skipped"
            methods = [m for m in methods if not m.startswith("sb3")]
            print(skipped)
    specs = []
    for task in args.tasks:
        for method in methods:
            if method in SEGCTL_PRESETS:
                budget = args.ac_trials or settings["ac_trials"][task]
            elif method == "sb3-sac":
                budget = args.sac_steps or settings["sac_steps"][task]
            else:
                budget = args.ppo_steps or settings["ppo_steps"][task]
            for seed in range(seeds):
                export = str(args.export_runs) if args.export_runs and method not in SEGCTL_PRESETS and seed == 0 else None
                specs.append((method, task, seed, budget, export))
    started = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    partial = args.out / "partial.jsonl"  # each finished job, so a long run that is stopped keeps what it did
    if args.fresh:
        partial.write_text("")
    done = load_partial(partial)
    results = [done[key] for key in map(spec_key, specs) if key in done]
    todo = [spec for spec in specs if spec_key(spec) not in done]
    print(f"{len(results)} of {len(specs)} jobs already in {partial}; running {len(todo)}", flush=True)
    with ProcessPoolExecutor(args.jobs, max_tasks_per_child=1) as pool:
        for spec, result in zip(todo, pool.map(job, todo)):
            results.append(result)
            with open(partial, "a") as handle:
                handle.write(json.dumps({"spec": spec_key(spec), "result": list(result)}) + "\n")
    order = {spec_key(spec): index for index, spec in enumerate(specs)}
    results.sort(key=lambda r: order[(r[0], r[1], r[2], budgets_of(specs)[(r[0], r[1])])])
    lqr = {task: lqr_return(task) for task in args.tasks}
    rows = summarise(results, lqr)
    machine = machine_info()
    figures = plot(results, args.out, args.tasks)
    budgets = {f"{m}/{t}": b for m, t, _, b, _ in specs}
    output = {"scale": scale, "machine": machine, "seeds": seeds, "budgets": budgets, "argv": sys.argv[1:], "sb3_settings": SB3_SETTINGS, "skipped": skipped,
              "seconds": time.perf_counter() - started, "rows": rows, "figures": figures,
              "runs": [{"method": m, "task": t, "seed": s, **r} for m, t, s, r in results]}
    (args.out / "results.json").write_text(json.dumps(output, indent=2))
    label = f"{scale}, budgets overridden: {' '.join(sys.argv[1:])}" if overridden else scale
    (args.out / "results.md").write_text(markdown(rows, machine, label))
    print(markdown(rows, machine, label))


if __name__ == "__main__":
    main()
