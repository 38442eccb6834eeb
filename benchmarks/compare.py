"""Side by side on the same machine: segctl's learners, a control engineer's system
identification + LQR, Stable-Baselines3 / sb3-contrib peers (SAC, high-replay SAC, CrossQ,
TQC, PPO), the saturated discrete LQR, and the thesis (quoted), on every task of the thesis.

    .venv/bin/python benchmarks/compare.py --quick        # a few minutes
    .venv/bin/python benchmarks/compare.py --full         # the whole table (CPU-hours; resumable)
    pip install -e .[bench]                               # Stable-Baselines3 and sb3-contrib

Tasks are the thesis presets ac-link.toml, ac-link-wheel.toml and ac-full.toml: observed
variables, reward Q and P, start state, 8 s trials at 0.02 s. Each has a realistic variant
(`link-realistic`, ...): the same task on configs/plant-realistic.toml's plant, every real trial on
its own draw, the learner seeing what the sensors report; there segctl runs mbac's realistic presets
(mbac-link-wheel-realistic, mbac-full-realistic, mbac-link-memory-realistic; segctl-mbac-linear: the
linear-start presets; segctl-mbac-filtered: the filtered ones), and every
method's final policy is also evaluated as `segctl evaluate --horizon 60 --plant
configs/plant-realistic.toml --plant-draws 20 --set random_starts=0` would: the held fraction, the
60-s return against the LQR's (with its Kalman filter) on the same draws, the wheel's drift. segctl's learners run from their
own presets of each task (SEGCTL_PRESETS: ac-, er-ac-, mlac- and mbac-, and mbac-link-memory for link-only),
which share all of that.
`sysid-lqr` is segctl.rl.policies.sysid's recipe. Every method is evaluated greedily after every trial
through segctl's one rollout path (`segctl.rl.policies.policy.rollout`), and "balanced" is train-ac's
definition. A run ends at its budget or once its last `--stop-after` evaluations all balanced
(default 10 consecutive trials), the same rule for every method.

Resumable: each finished job is appended to --out/partial.jsonl, and a long peer run saves
itself every few minutes under --out/checkpoints/ (benchmarks/peers.py), so a killed --full
run started again loses at most that. Writes results.json, results.md and learning-curve PNGs
(greedy return against trials and against wall-clock seconds, one figure per task) to --out.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, NamedTuple

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.peers import PEER_SETTINGS, PEERS, PredictPolicy, export_actor, run_peer
from segctl.config import EvaluateConfig, TrainAcConfig, read_toml, validate_config
from segctl.evaluation import evaluate_policy, evaluation_summary
from segctl.rl.kernel.actor_critic import first_balanced_index
from segctl.rl.policies.policy import Policy, env_for
from segctl.rl.policies.policy import lqr_return as config_lqr_return
from segctl.rl.policies.sysid import SysidLqr
from segctl.rl.training import Trainer, learner_settings
from segctl.segway.reward import observed_indices, weight_matrix

THESIS_TASKS = {"link": "ac-link.toml", "link-wheel": "ac-link-wheel.toml", "full": "ac-full.toml"}
REALISTIC = "-realistic"
"""A task's variant on configs/plant-realistic.toml's plant."""
TASKS = [*THESIS_TASKS, *(task + REALISTIC for task in THESIS_TASKS)]
PLANT_FILE = REPO / "configs" / "plant-realistic.toml"
SEGCTL_PRESETS = {  # method -> task -> preset; every preset of a task shares its reward, start and trial
    "segctl": THESIS_TASKS,
    "segctl-er-ac": {"link": "er-ac-link.toml", "link-wheel": "er-ac-link-wheel.toml", "full": "er-ac-full.toml"},
    "segctl-mlac": {"link": "mlac-link.toml", "link-wheel": "mlac-link-wheel.toml", "full": "mlac-full.toml"},
    "segctl-mbac": {"link": "mbac-link.toml", "link-wheel": "mbac-link-wheel.toml", "full": "mbac-full.toml",
                    "link-wheel-realistic": "mbac-link-wheel-realistic.toml",
                    "full-realistic": "mbac-full-realistic.toml"},
    # link-only with a memory of its input (input_memory)
    "segctl-mbac-memory": {"link": "mbac-link-memory.toml", "link-realistic": "mbac-link-memory-realistic.toml"},
    # mbac's linear start (issue 39): the identified LQR from the first trial; on the realistic plant with the
    # profiled dead-zone inverse, the held policy and (link + wheel) integral action on the wheel
    "segctl-mbac-linear": {"link-wheel": "mbac-link-wheel-linear.toml", "full": "mbac-full-linear.toml",
                           "link-wheel-realistic": "mbac-link-wheel-realistic-integral.toml",
                           "full-realistic": "mbac-full-realistic-linear.toml"},
    # and the policy reading the link angle through a complementary filter, the inverse's band x1.5, profiled
    # with each real trial its own model (the realistic plant's regulation presets, issue 39's ninth round; on
    # link-only the filter alone, the twelfth round's)
    "segctl-mbac-filtered": {"link-wheel-realistic": "mbac-link-wheel-realistic-filtered.toml",
                             "full-realistic": "mbac-full-realistic-filtered.toml",
                             "link-realistic": "mbac-link-memory-realistic-filtered.toml"},
}
EVALUATION = {"horizon": 60.0, "plant_draws": 20, "random_starts": 0}
"""The realistic tasks' evaluation of each final policy (EvaluateConfig; its plant is the task's)."""
SYSID = "sysid-lqr"
METHODS = [*SEGCTL_PRESETS, SYSID, *PEERS]
THESIS = {  # quoted from the thesis, not rerun: first balanced trial and seconds per trial
    "link": {"trials_to_balance": 80, "ms_per_trial": 703.0},
    "link-wheel": {"trials_to_balance": 400, "ms_per_trial": 4452.0},
    "full": {"ms_per_trial": 156000.0},  # Section 3.2: abandoned as infeasible at 156 s a trial
}
SETTINGS = {**PEER_SETTINGS,
            SYSID: "one trial of uniform random input, then the discrete LQR (reward's Q, P) of a least-squares "
                   "linear model y+ = A y + B u of the observed variables, refitted after every trial on all "
                   "transitions with |alpha| < 0.8 (segctl/rl/policies/sysid.py)"}
SCALES = {  # peers' and sysid-lqr's budgets in trials; segctl's learners take their preset's own unless --ac-trials
    "quick": {"seeds": 2, "peer_trials": {"link": 20, "link-wheel": 20, "full": 20}, "sysid_trials": 20},
    "full": {"seeds": 3, "peer_trials": {"link": 200, "link-wheel": 200, "full": 200}, "sysid_trials": 30,
             "per_method": {"sb3-sac-hr": 150, "sb3-crossq": 100, "sb3-tqc": 150, "sb3-ppo": 1000}},
}


def base_task(task: str) -> str:
    """The thesis task a (realistic) task varies."""
    return task.removesuffix(REALISTIC)


def task_config(task: str, trials: int | None = None, method: str = "segctl") -> TrainAcConfig:
    presets = SEGCTL_PRESETS.get(method, {})
    data = read_toml(REPO / "configs" / (presets[task] if task in presets else THESIS_TASKS[base_task(task)]))
    if task.endswith(REALISTIC) and "plant" not in data:
        data["plant"] = read_toml(PLANT_FILE)["plant"]
    if trials:
        data["trials"] = trials
    data["eval_every"] = 1
    return validate_config(TrainAcConfig, data)


class Job(NamedTuple):
    method: str
    task: str
    seed: int
    budget: int  # trials
    stop_after: int  # consecutive balanced evaluations that end a run (0: the whole budget)
    export_to: str | None  # a run store for the peer's exported actor (segctl evaluate)
    checkpoints: str | None  # where a peer saves itself while it runs

    @property
    def key(self) -> tuple[str, str, int, int, int]:
        """What makes two jobs the same job."""
        return self.method, self.task, self.seed, self.budget, self.stop_after


def first_balanced(evaluations: list[tuple[int, bool, float, float, int]]) -> tuple[int, float, int] | None:
    """(trial, seconds, steps) of the first evaluation from which all later ones balanced."""
    index = first_balanced_index([is_balanced for _, is_balanced, *_ in evaluations])
    if index is None:
        return None
    trial, _, _, seconds, steps = evaluations[index]
    return trial, seconds, steps


def peak_memory_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def balanced_run_ended(evaluations: list[tuple[Any, ...]], stop_after: int) -> bool:
    return stop_after > 0 and len(evaluations) >= stop_after and all(e[1] for e in evaluations[-stop_after:])


def run_learner(job: Job) -> dict[str, Any]:
    """segctl's learner from its preset, or sysid-lqr: one record per trial, a greedy evaluation each."""
    config = task_config(job.task, job.budget, job.method).model_copy(update={"seed": job.seed})
    steps_per_trial = round(config.trial.duration / config.trial.sample_time)
    if job.method == SYSID:
        learner: Any = SysidLqr(env_for(config), tuple(config.observed),
                                weight_matrix(config.reward.state_weights, len(config.observed)),
                                config.reward.input_weight, np.array(config.trial.start_state), job.seed,
                                balance_window=config.balance.window, balance_threshold=config.balance.threshold)
    else:
        learner = Trainer(config, learner_settings(config))
    evaluations: list[tuple[int, bool, float, float, int]] = []
    wall, cpu = 0.0, time.process_time()
    while learner.trials_done < job.budget and not balanced_run_ended(evaluations, job.stop_after):
        started = time.perf_counter()
        record = learner.next_trial()
        wall += time.perf_counter() - started
        if "greedy_return" in record:
            evaluations.append((record["trial"], record["greedy_balanced"], record["greedy_return"], wall,
                                record["trial"] * steps_per_trial))
    result = {"evaluations": evaluations, "wall_seconds": wall, "cpu_seconds": time.process_time() - cpu,
              "trials": learner.trials_done, "steps": learner.trials_done * steps_per_trial, "peak_mb": peak_memory_mb()}
    if job.task.endswith(REALISTIC):
        final = learner.policy if job.method == SYSID else learner.policy({"method": job.method})
        result["minute"] = minute_figures(config, final)
    return result


MINUTE_FIGURES = ("policy_held_fraction", "policy_fell_fraction", "median_return_ratio", "worst_return_ratio",
                  "policy_drift_wheel_rate", "policy_drift_wheel_angle", "lqr_held_fraction")


def minute_figures(config: TrainAcConfig, policy: Policy) -> dict[str, Any]:
    """A realistic task's final policy over a minute on fresh draws of its plant, beside the LQR (EVALUATION)."""
    evaluation = evaluate_policy(EvaluateConfig(plant=config.plant, **EVALUATION), config, policy)
    summary = evaluation_summary(evaluation.rows, evaluation.horizon)
    return {figure: summary[figure] for figure in MINUTE_FIGURES}


def make_peer_env(task: str) -> Any:
    """segctl/Segway-v1 with the task's reward: its observation is the task's observed variables."""
    import gymnasium

    config = task_config(task)
    return gymnasium.make("segctl/Segway-v1", observed=config.observed, state_weights=config.reward.state_weights,
                          input_weight=config.reward.input_weight, parameters=config.segway.model_dump(),
                          plant=config.plant.model_dump())


def run_sb3(job: Job) -> dict[str, Any]:
    config = task_config(job.task).model_copy(update={"seed": job.seed})
    folder = Path(job.checkpoints) / "-".join(map(str, job.key)) if job.checkpoints else None
    result, model = run_peer(job.method, config, lambda: make_peer_env(job.task), env_for(config), job.seed,
                             job.budget, job.stop_after, folder)
    result["peak_mb"] = peak_memory_mb()
    if job.task.endswith(REALISTIC):
        result["minute"] = minute_figures(config, PredictPolicy(model, observed_indices(config.observed),
                                                                config.segway.max_input))
    if job.export_to:
        actor = export_actor(model, job.method, config.observed, config.segway.max_input)
        if actor is not None:
            export_run(Path(job.export_to), job.task, actor, result, job.method, job.seed)
    if folder:
        from benchmarks.peers import Checkpoints

        Checkpoints(folder).clear()
    return result


def export_run(root: Path, task: str, actor: Any, result: dict[str, Any], method: str, seed: int) -> None:
    """A train-ac run holding the peer's exported actor, for `segctl evaluate`."""
    from segctl.rl.policies.mlp import MLP_POLICY_FILE, save_mlp_policy
    from segctl.runs import claim_run

    config = task_config(task).model_copy(update={"seed": seed})
    run, lock = claim_run(root, "train-ac", config.model_dump(mode="json"), ["benchmarks/compare.py", method, task], seed)
    save_mlp_policy(run.artifact(MLP_POLICY_FILE), actor)
    final = result["evaluations"][-1] if result["evaluations"] else None
    run.write_summary({"method": method, "final_greedy_return": final[2] if final else None,
                       "trials": result["trials"], "first_balanced_trial": (first_balanced(result["evaluations"]) or [None])[0]})
    run.finish("completed")
    lock.release()


def lqr_return(task: str) -> float:
    """The saturated LQR's return on the task (on a realistic task the observer LQR: the library's lqr_return)."""
    return config_lqr_return(task_config(task))


def run_job(job: Job) -> tuple[str, str, int, dict[str, Any]]:
    result = run_sb3(job) if job.method in PEERS else run_learner(job)
    return job.method, job.task, job.seed, {**result, "cpu": machine_info()["cpu"]}  # a table may span machines


def load_partial(path: Path) -> dict[tuple[Any, ...], tuple[str, str, int, dict[str, Any]]]:
    """Finished jobs of an earlier run (a torn last line, from a kill, is ignored)."""
    done = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
            done[tuple(entry["spec"])] = tuple(entry["result"])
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
                # the best greedy evaluation of the run, balanced for good or not (a peer that balances at
                # times but never for good shows here how close it came)
                "best_return_ratio": median_or_none([min(e[2] / lqr[task] for e in r["evaluations"])
                                                     if r["evaluations"] else None for r in runs]),
                "budget_trials": median_or_none([r["trials"] for r in runs]),
                "wall_seconds": median_or_none([r["wall_seconds"] for r in runs]),
                "cpu_seconds": median_or_none([r.get("cpu_seconds") for r in runs]),
                "ms_per_trial": median_or_none([1000 * r["wall_seconds"] / max(r["trials"], 1) for r in runs]),
                "us_per_step": median_or_none([1e6 * r["wall_seconds"] / max(r["steps"], 1) for r in runs]),
                "peak_mb": median_or_none([r["peak_mb"] for r in runs]),
                # realistic tasks: the final policies over a minute on fresh draws (minute_figures)
                "held_60s": median_or_none([r["minute"]["policy_held_fraction"] for r in runs if "minute" in r]),
                "fell_60s": median_or_none([r["minute"]["policy_fell_fraction"] for r in runs if "minute" in r]),
                "return_ratio_60s": median_or_none([r["minute"]["median_return_ratio"] for r in runs if "minute" in r]),
                "drift_60s": median_or_none([r["minute"]["policy_drift_wheel_rate"] for r in runs if "minute" in r]),
            })
        rows.append({"task": task, "method": "lqr (reference)", "final_greedy_return": lqr[task], "return_ratio_to_lqr": 1.0})
        if task in THESIS:
            rows.append({"task": task, "method": "thesis (quoted)", **THESIS[task]})
    return rows


COLUMNS = ["task", "method", "seeds", "balanced_seeds", "trials_to_balance", "trials_to_balance_spread", "steps_to_balance",
           "seconds_to_balance", "seconds_to_balance_spread", "final_greedy_return", "return_ratio_to_lqr",
           "best_return_ratio",
           "budget_trials", "wall_seconds", "cpu_seconds", "ms_per_trial", "us_per_step", "peak_mb",
           "held_60s", "fell_60s", "return_ratio_60s", "drift_60s"]
COLOURS = {"segctl": "tab:blue", "segctl-er-ac": "tab:purple", "segctl-mlac": "tab:red", "segctl-mbac": "tab:pink",
           "segctl-mbac-memory": "tab:cyan", "segctl-mbac-linear": "darkblue", "segctl-mbac-filtered": "darkcyan",
           SYSID: "black",
           "sb3-sac": "tab:orange", "sb3-sac-hr": "tab:brown", "sb3-crossq": "tab:green", "sb3-tqc": "tab:olive",
           "sb3-ppo": "tab:gray"}


def markdown(rows: list[dict[str, Any]], machine: dict[str, Any], label: str, cpu_hours: float, stop_after: int) -> str:
    def cell(value: Any) -> str:
        if value is None:
            return "–"
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    lines = [f"# segctl, system identification + LQR and deep-RL peers on segctl/Segway-v1 ({label})", "",
             f"Machine: {machine['cpu']}, {machine['cores']} cores, Python {machine['python']} (this report); the jobs' "
             f"CPUs: {machine['job_cpus']}; "
             f"CPU time of the whole table: {cpu_hours:.2f} CPU-hours.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(row.get(c)) for c in COLUMNS) + " |" for row in rows]
    lines += ["", "Medians over seeds; spreads are min–max. Every method is evaluated greedily after every trial; "
              "'to balance': the first greedy evaluation from which every later one balanced (|alpha| < 0.1 rad over "
              f"the last 2 s). A run ends at its budget or after {stop_after} balanced evaluations in a row (the same "
              "rule for every method), so final_greedy_return is the return where it stopped. A method that did not "
              "balance within its budget_trials has no 'to balance' figures, and its wall_seconds is a lower bound on "
              "its time to balance. Peers run on one thread. Thesis rows are quoted, not rerun.", ""]
    lines += [f"- {name}: {text}" for name, text in SETTINGS.items()]
    return "\n".join(lines) + "\n"


def plot(results: list[tuple[str, str, int, dict[str, Any]]], out: Path, tasks: list[str],
         lqr: dict[str, float]) -> list[str]:
    """One figure per task: |greedy return| / |LQR return| against trials and against seconds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for task in tasks:
        fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
        for method in dict.fromkeys(m for m, t, _, _ in results if t == task):
            for k, (m, t, _, r) in enumerate(x for x in results if x[0] == method and x[1] == task):
                if not r["evaluations"]:
                    continue
                trials, _, returns, seconds, _ = zip(*r["evaluations"])
                ratio = np.array(returns) / lqr[task]
                colour = COLOURS.get(method, "tab:cyan")
                axes[0].plot(trials, ratio, color=colour, alpha=0.7, label=method if k == 0 else None)
                axes[1].plot(np.maximum(seconds, 1e-3), ratio, color=colour, alpha=0.7,
                             label=method if k == 0 else None)
        for ax, label in ((axes[0], "trials (episodes)"), (axes[1], "wall-clock seconds")):
            ax.set_xlabel(label)
            ax.set_ylabel("greedy return / LQR return")
            ax.set_yscale("log")
            ax.axhline(1.0, color="black", lw=0.8, ls=":")
            ax.set_xscale("log")
        if axes[0].get_legend_handles_labels()[0]:  # a task with no finished run yet has no curves to name
            axes[0].legend(fontsize=8, ncol=2)
        fig.suptitle(f"{task}: greedy return during learning (1 = the saturated LQR; lower is better)")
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


PAGE = Path("docs") / "peers.md"
"""The page whose comparison tables --readme rewrites, between its markers (page_markers)."""


def page_markers(tasks: list[str]) -> tuple[str, str]:
    """The markers of the tables --readme rewrites: the realistic tasks' tables apart from the thesis tasks'."""
    kind = "-realistic" if all(task.endswith(REALISTIC) for task in tasks) else ""
    return f"<!-- compare-table{kind}-start -->", f"<!-- compare-table{kind}-end -->"


def readme_section(rows: list[dict[str, Any]], finished: int, jobs: int, cpu_hours: float) -> str:
    """docs/peers.md's comparison tables and per-task verdicts, from the results (printed by --readme)."""
    progress = f"all {jobs} jobs" if finished == jobs else f"{finished} of {jobs} jobs so far"
    lines = [f"Measured: {progress}, {cpu_hours:.1f} CPU-hours.", ""]
    for task in dict.fromkeys(r["task"] for r in rows):
        measured = [r for r in rows if r["task"] == task and r.get("seeds")]
        minute = task.endswith(REALISTIC)  # the final policies over a minute on fresh draws (minute_figures)
        lines += [f"**{task}**", "", "| method | balanced | trials to balance, median (spread) | seconds to balance "
                  "| \\|return\\| / LQR at the stop | best \\|return\\| / LQR | trials run | CPU s |"
                  + (" held over 60 s | 60-s \\|return\\| / LQR | wheel drift at 60 s (rad/s) |" if minute else ""),
                  "|---|---|---|---|---|---|---|---|" + ("---|---|---|" if minute else "")]
        for r in sorted(measured, key=lambda r: (r["trials_to_balance"] is None, r["trials_to_balance"] or 0)):
            trials = "–" if r["trials_to_balance"] is None else f"{r['trials_to_balance']:g} ({r['trials_to_balance_spread']})"
            seconds = "–" if r["seconds_to_balance"] is None else f"{r['seconds_to_balance']:.3g}"
            line = (f"| {r['method']} | {r['balanced_seeds']}/{r['seeds']} | {trials} | {seconds} | "
                    f"{r['return_ratio_to_lqr']:.3g} | {r['best_return_ratio']:.3g} | {r['budget_trials']:g} | "
                    f"{r.get('cpu_seconds') or 0:.3g} |")
            if minute:
                line += "".join(" – |" if r.get(key) is None else f" {r[key]:.3g} |"
                                for key in ("held_60s", "return_ratio_60s", "drift_60s"))
            lines.append(line)
        balanced = [r for r in measured if r["trials_to_balance"] is not None]
        if balanced:
            fewest = min(balanced, key=lambda r: r["trials_to_balance"])
            ours = [r for r in balanced if r["method"].startswith("segctl")]
            best_ours = min(ours, key=lambda r: r["trials_to_balance"]) if ours else None
            count = fewest["trials_to_balance"]
            tied = [r["method"] for r in balanced if r["trials_to_balance"] == count]
            verdict = (f"Fewest trials: <!-- {task}-fewest-trials --> {' and '.join(f'`{m}`' for m in tied)}, median "
                       f"{count:g} trial{'' if count == 1 else 's'}")
            if best_ours and best_ours["method"] not in tied:
                verdict += (f"; segctl's best, `{best_ours['method']}`, needs {best_ours['trials_to_balance']:g} "
                            f"({best_ours['trials_to_balance'] / max(fewest['trials_to_balance'], 1):.3g}x as many)")
            beating = [r for r in balanced if r["method"] in PEERS and best_ours
                       and r["trials_to_balance"] < best_ours["trials_to_balance"]]
            if beating:
                verdict += ("; deep-RL peers that need fewer trials than segctl's best: " + ", ".join(
                    f"`{r['method']}` ({r['trials_to_balance']:g}, {r['balanced_seeds']}/{r['seeds']} seeds)"
                    for r in sorted(beating, key=lambda r: r["trials_to_balance"])))
            lines += ["", verdict + "."]
        lines.append("")
    return "\n".join(lines)


def plan_jobs(args: argparse.Namespace, methods: list[str], settings: dict[str, Any], seeds: int) -> list[Job]:
    """Every job, seed by seed (a partial table covers every method early), cheap learners first."""
    jobs = []
    for seed in range(seeds):
        for method in methods:
            for task in args.tasks:
                if method in SEGCTL_PRESETS and task not in SEGCTL_PRESETS[method]:
                    continue  # a preset for some tasks only
                if method in SEGCTL_PRESETS:
                    budget = args.ac_trials or task_config(task, method=method).trials
                elif method == SYSID:
                    budget = args.peer_trials or settings["sysid_trials"]
                else:
                    budget = args.peer_trials or settings.get("per_method", {}).get(
                        method, settings["peer_trials"][base_task(task)])
                export = str(args.export_runs) if args.export_runs and method in PEERS and seed == 0 else None
                jobs.append(Job(method, task, seed, budget, args.stop_after, export, str(args.out / "checkpoints")))
    return jobs


def write_outputs(args: argparse.Namespace, jobs: list[Job], finished: dict[tuple[Any, ...], Any], label: str,
                  extra: dict[str, Any]) -> str:
    tasks = list(args.tasks)
    results = sorted((finished[job.key] for job in jobs if job.key in finished),
                     key=lambda r: (tasks.index(r[1]), METHODS.index(r[0]), r[2]))
    lqr = {task: lqr_return(task) for task in tasks}
    rows = summarise(results, lqr)
    machine = machine_info()
    cpus = Counter(r[3].get("cpu", "not recorded (before the jobs recorded it)") for r in results)
    machine["job_cpus"] = ", ".join(f"{cpu} ({count} jobs)" for cpu, count in cpus.most_common())
    figures = plot(results, args.out, tasks, lqr)
    cpu_hours = sum(r[3].get("cpu_seconds", r[3]["wall_seconds"]) for r in results) / 3600
    output = {**extra, "machine": machine, "budgets": {f"{j.method}/{j.task}": j.budget for j in jobs},
              "stop_after": args.stop_after, "argv": sys.argv[1:], "settings": SETTINGS, "jobs": len(jobs),
              "finished_jobs": len(results), "cpu_hours": cpu_hours, "rows": rows, "figures": figures,
              "runs": [{"method": m, "task": t, "seed": s, **r} for m, t, s, r in results]}
    text = markdown(rows, machine, f"{label}; {len(results)} of {len(jobs)} jobs", cpu_hours, args.stop_after)
    (args.out / "results.json").write_text(json.dumps(output, indent=2))
    (args.out / "results.md").write_text(text)
    if args.readme:
        section = readme_section(rows, len(results), len(jobs), cpu_hours)
        readme = REPO / PAGE
        start, end = page_markers(tasks)
        before, rest = readme.read_text().split(start, 1)
        _, after = rest.split(end, 1)
        readme.write_text(f"{before}{start}\n{section}\n{end}{after}")
        return section
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--seeds", type=int)
    parser.add_argument("--tasks", nargs="+", default=list(THESIS_TASKS), choices=TASKS,
                        help="the thesis tasks by default; add '-realistic' for a task on the realistic plant")
    parser.add_argument("--methods", nargs="+", default=METHODS, choices=METHODS)
    parser.add_argument("--peer-trials", type=int, help="every peer's (and sysid-lqr's) budget in trials")
    parser.add_argument("--ac-trials", type=int, help="segctl learners' budget (default: each preset's own)")
    parser.add_argument("--stop-after", type=int, default=10,
                        help="end a run after this many balanced evaluations in a row (0: run the whole budget)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--export-runs", type=Path, help="store peers' actors as train-ac runs here (for segctl evaluate)")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "out")
    parser.add_argument("--fresh", action="store_true", help="forget the finished jobs in --out/partial.jsonl")
    parser.add_argument("--readme", action="store_true",
                        help="write docs/peers.md's comparison tables (between its compare-table markers) at the end")
    parser.add_argument("--report-only", action="store_true", help="write the outputs from partial.jsonl, run nothing")
    args = parser.parse_args()
    if args.fresh and args.report_only:
        parser.error("--fresh forgets finished jobs and --report-only runs none: together they would only "
                     "delete partial.jsonl")
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: at least 1")
    if args.seeds is not None and args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: at least one seed")
    scale = "full" if args.full else "quick"
    settings = SCALES[scale]
    overridden = any(v is not None for v in (args.seeds, args.peer_trials, args.ac_trials))
    seeds = args.seeds or settings["seeds"]
    methods = list(dict.fromkeys(args.methods))
    skipped = None
    if any(m in PEERS for m in methods):
        try:
            import sb3_contrib  # noqa: F401
            import stable_baselines3  # noqa: F401
        except ImportError:
            skipped = "Stable-Baselines3 / sb3-contrib are not installed (pip install -e .[bench]); peer rows skipped"
            methods = [m for m in methods if m not in PEERS]
            print(skipped)
    started = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    partial = args.out / "partial.jsonl"  # each finished job, so a long run that is stopped keeps what it did
    if args.fresh and partial.exists() and partial.stat().st_size:
        kept = partial.with_name(f"partial.jsonl.before-fresh-{int(time.time())}")
        partial.rename(kept)  # forgotten, not lost
        print(f"--fresh: the finished jobs are set aside in {kept}; every job runs again", flush=True)
    jobs = plan_jobs(args, methods, settings, seeds)
    finished = load_partial(partial)
    pending = [job for job in jobs if job.key not in finished]
    todo = [] if args.report_only else pending
    print(f"{len(jobs) - len(pending)} of {len(jobs)} jobs already in {partial}; "
          + ("reporting only" if args.report_only else f"running {len(todo)}"), flush=True)
    label = f"{scale}, budgets overridden: {' '.join(sys.argv[1:])}" if overridden else scale
    extra = {"scale": scale, "seeds": seeds, "skipped": skipped}
    with ProcessPoolExecutor(args.jobs, max_tasks_per_child=1) as pool:
        running = {pool.submit(run_job, job): job for job in todo}
        for future in as_completed(running):
            job, result = running[future], future.result()
            finished[job.key] = result
            with open(partial, "a") as handle:
                handle.write(json.dumps({"spec": list(job.key), "result": list(result)}) + "\n")
            first = first_balanced(result[3]["evaluations"])
            print(f"[{time.perf_counter() - started:7.0f} s] {job.method} {job.task} seed {job.seed}: "
                  f"{result[3]['trials']} trials, balanced from {first[0] if first else '-'}", flush=True)
            write_outputs(args, jobs, finished, label, {**extra, "seconds": time.perf_counter() - started})
    print(write_outputs(args, jobs, finished, label, {**extra, "seconds": time.perf_counter() - started}))


if __name__ == "__main__":
    main()
