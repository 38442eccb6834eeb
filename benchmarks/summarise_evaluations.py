"""Figures of the evaluate runs in a store, over the seeds of their train-ac runs: the minute-long view.

    segctl train-ac --config configs/mbac-link-wheel.toml --seeds 1000-1009 --jobs 2
    for run in runs/train-ac/*; do segctl evaluate $run --horizon 60; done
    .venv/bin/python benchmarks/summarise_evaluations.py runs [--json benchmarks/results/....json] [--per-seed]

Per group of evaluated train-ac runs with the same config (all but the seed) and the same evaluation
(horizon, plant, draws): the median, the IQM and 95 % bootstrap intervals over seeds of the thesis
start's return ratio (the evaluation's horizon, and the training trial's length), of the median ratio
over every start and draw, of the held fraction, and of the drift at the end (|beta_dot|, |beta|),
beside the training run's first balanced trial (with how many seeds balanced at all: one that never did
has no first balanced trial to count). With --per-seed, a line for each seed as the results files list
them: seed, first balanced trial ("never"), held fraction, median 60-s return ratio, wheel rate at the end
(rad/s), and for mbac's linear_start the last design a real trial confirmed (its gains).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segctl.files import load_npz  # noqa: E402
from segctl.stats import describe  # noqa: E402

FIGURES = ("return_ratio", "trial_return_ratio", "median_return_ratio", "worst_return_ratio", "policy_held_fraction",
           "policy_fell_fraction", "policy_drift_wheel_rate", "policy_drift_wheel_angle")
IGNORED = ("seed", "trials", "eval_every", "checkpoint_every")


def read(path: Path) -> dict:
    return json.loads(path.read_text())


def confirmed_design(trained: Path) -> list[float] | None:
    """The gains of the last design mbac's linear_start confirmed in a real trial (checkpoint.npz), rounded;
    None for a learner without one, or before any design held."""
    checkpoint = trained / "checkpoint.npz"
    if not checkpoint.exists():
        return None
    gains = next((v for k, v in load_npz(checkpoint, "checkpoint").items() if k.endswith("mbac_linear_confirmed")),
                 None)
    return None if gains is None or not gains.any() else [round(float(g), 2) for g in gains]


def per_seed_line(record: dict) -> str:
    """One seed's figures, in the order the results files list them."""
    first = record["first_balanced_trial"]
    ratio = record["median_return_ratio"]
    rate = record["policy_drift_wheel_rate"]
    return " ".join(str(v) for v in (
        record["seed"], "never" if first is None else first, record["policy_held_fraction"],
        "-" if ratio is None else round(ratio, 3), "-" if rate is None else round(rate, 3),
        record["design"] or "-"))


def figure_line(figure: str, stats: dict, seeds: int) -> str:
    """A figure's median, IQM and CI over seeds; the first balanced trial says how many of `seeds` had one."""
    if not stats["n"]:
        return f"{figure}: none (0 of {seeds} seeds)"
    line = f"{figure}: median {stats['median']:.4g}, IQM {stats['iqm']:.4g}, 95 % CI of the IQM {stats['iqm_ci95']}"
    if figure == "first_balanced_trial" and stats["n"] < seeds:
        line += f" ({stats['n']} of {seeds} seeds balanced)"
    return line


def groups(store: Path) -> dict[str, list[dict]]:
    """Evaluations by (training config without the seed, evaluation config): one record per seed."""
    found: dict[str, dict[int, dict]] = {}
    for run in sorted((store / "evaluate").glob("*/")):
        info, summary = read(run / "run.json"), run / "summary.json"
        if info.get("status") != "completed" or not summary.exists() or not info.get("parents"):
            continue
        trained = store / "train-ac" / info["parents"][0]
        if not (trained / "summary.json").exists():
            continue
        training = {k: v for k, v in read(trained / "config.json").items() if k not in IGNORED}
        evaluation = {k: v for k, v in read(run / "config.json").items() if k != "seed"}
        key = json.dumps({"training": training, "evaluation": evaluation}, sort_keys=True)
        figures = read(summary)
        record = {figure: figures.get(figure) for figure in FIGURES}
        record["first_balanced_trial"] = read(trained / "summary.json").get("first_balanced_trial")
        record["seed"] = int(read(trained / "run.json")["seed"])
        record["design"] = confirmed_design(trained)
        found.setdefault(key, {})[record["seed"]] = record  # the newest per seed
    return {key: [by_seed[seed] for seed in sorted(by_seed)] for key, by_seed in found.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--per-seed", action="store_true", help="a line of figures for each seed as well")
    args = parser.parse_args()
    if not (args.store / "evaluate").is_dir():
        parser.error(f"{args.store} holds no evaluate runs")
    results = []
    for key, records in groups(args.store).items():
        setting = json.loads(key)
        row = {"learner": setting["training"].get("learner"), "plant": setting["evaluation"].get("plant"),
               "horizon": setting["evaluation"].get("horizon"), "seeds": len(records)}
        for figure in (*FIGURES, "first_balanced_trial"):
            values = [r[figure] for r in records if r[figure] is not None]
            row[figure] = describe(values)
        results.append(row)
        print(f"{len(records)} seeds, horizon {row['horizon']}:")
        for figure in (*FIGURES, "first_balanced_trial"):
            d = row[figure]
            if d["n"] or figure == "first_balanced_trial":  # no seed balanced: say so, not nothing
                print("  " + figure_line(figure, d, len(records)))
        if args.per_seed:
            print("  per seed: seed, first balanced, held, median return ratio, wheel rate, confirmed design")
            for record in records:
                print("  " + per_seed_line(record))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
