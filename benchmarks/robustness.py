"""Each preset's final policy through a fixed battery of imperfect plants, over a minute, beside the LQR.

    .venv/bin/python benchmarks/robustness.py [--presets mbac-link-wheel.toml ...] [--seeds 1000-1009]
        [--draws 20] [--out benchmarks/results/robustness] [--report-only]

For each preset and hold-out seed: one `segctl train-ac` run (the whole preset), then for each condition
`segctl evaluate --horizon 60 --plant-draws N` from the thesis start on that condition's plant: the
held and fell fractions, the median 60-s return ratio against the LQR on the same plants and noise
(the observer LQR of rl/policies/policy.py on an imperfect plant) and the drift at the end, for the policy and
the LQR. Each finished (preset, seed, condition) is one line of `partial.jsonl`, so a killed run
resumes where it stopped; `results.json` and `results.md` (median over seeds per preset and condition)
are written from it after every line. Noise levels are absolute (rad, rad/s), not a fraction of each
signal's RMS.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO, check_train_ac, newest, segctl  # noqa: E402
from segctl.runs import Run  # noqa: E402

PRESETS = ("mbac-link-wheel.toml", "mbac-full.toml", "mbac-link-memory.toml")
REALISTIC = [f"plant.{key}={value}" for key, value in (
    ("noise_std", "[0.01,0.01,0.01,0.01]"), ("gyro_bias", "0.01"), ("encoder_counts", "[2048,2048]"),
    ("rates", '["sensor","difference"]'), ("input_delay", "0.02"), ("dead_zone", "0.5"),
    ("parameter_spread", "0.1"))]
CONDITIONS: dict[str, list[str]] = {
    "ideal": [],
    "noise 0.01": ["plant.noise_std=[0.01,0.01,0.01,0.01]"],
    "noise 0.05": ["plant.noise_std=[0.05,0.05,0.05,0.05]"],
    **{f"{counts} counts": [f"plant.encoder_counts=[{counts},{counts}]", 'plant.rates=["sensor","difference"]']
       for counts in (4096, 2048, 1024)},
    **{f"delay {ms} ms": [f"plant.input_delay={ms / 1000}"] for ms in (20, 40, 60)},
    **{f"dead zone {volts} V": [f"plant.dead_zone={volts}"] for volts in (0.5, 1.5)},
    **{f"parameters +-{pct} %": [f"plant.parameter_spread={pct / 100}"] for pct in (10, 30)},
    "realistic": REALISTIC,
}
FIGURES = ("policy_held_fraction", "policy_fell_fraction", "median_return_ratio", "worst_return_ratio",
           "policy_drift_wheel_rate", "lqr_held_fraction", "lqr_fell_fraction", "lqr_drift_wheel_rate")


def parse_seeds(text: str) -> list[int]:
    low, _, high = text.partition("-")
    seeds = list(range(int(low), int(high or low) + 1))
    if not seeds:
        raise ValueError(f"--seeds {text} names no seed")
    return seeds


def load_partial(path: Path) -> list[dict]:
    records = []
    if path.exists():
        for number, line in enumerate(path.read_text().splitlines(), 1):
            try:
                record = json.loads(line)
                records.append({key: record[key] for key in ("preset", "seed", "condition", *FIGURES)})
            except (json.JSONDecodeError, KeyError, TypeError):
                print(f"{path}:{number}: a damaged record, skipped (its job runs again)", file=sys.stderr)
    return records


def table(records: list[dict]) -> dict[str, dict[str, dict[str, float]]]:
    """Per preset and condition, the median over seeds of each figure."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for record in records:
        out.setdefault(record["preset"], {}).setdefault(record["condition"], {"seeds": 0})
    for preset, conditions in out.items():
        for condition, row in conditions.items():
            chosen = [r for r in records if r["preset"] == preset and r["condition"] == condition]
            row["seeds"] = len(chosen)
            for figure in FIGURES:
                values = [r[figure] for r in chosen if r[figure] is not None]
                row[figure] = statistics.median(values) if values else None
    return out


def write_results(out: Path, records: list[dict]) -> None:
    results = table(records)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["| preset | condition | seeds | held | fell | median ratio | worst ratio | drift rad/s | LQR held | LQR drift |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for preset, conditions in results.items():
        for condition, row in conditions.items():
            cells = [f"{row[f]:.3g}" if row[f] is not None else "-" for f in FIGURES]
            lines.append(f"| {preset} | {condition} | {row['seeds']} | {cells[0]} | {cells[1]} | {cells[2]} | "
                         f"{cells[3]} | {cells[4]} | {cells[5]} | {cells[7]} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    figure(out, results)


def figure(out: Path, results: dict[str, dict[str, dict[str, float]]]) -> None:
    """results.png: per condition, the median return ratio (bars, log scale) and the held fraction (dots)
    of each preset, the LQR at 1 by construction and its held fraction beside."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    conditions = [c for c in CONDITIONS if any(c in rows for rows in results.values())]
    fig, (ratio_ax, held_ax) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    width = 0.8 / max(len(results), 1)
    x = np.arange(len(conditions))
    for i, (preset, rows) in enumerate(results.items()):
        ratios = [rows.get(c, {}).get("median_return_ratio") or np.nan for c in conditions]
        held = [rows.get(c, {}).get("policy_held_fraction") for c in conditions]
        ratio_ax.bar(x + i * width - 0.4 + width / 2, ratios, width, label=preset.removesuffix(".toml"))
        held_ax.plot(x + i * width - 0.4 + width / 2, [np.nan if h is None else h for h in held], "o",
                     label=preset.removesuffix(".toml"))
    lqr_held = [np.nanmedian([rows.get(c, {}).get("lqr_held_fraction", np.nan) or np.nan for rows in results.values()])
                for c in conditions]
    held_ax.plot(x, lqr_held, "k_", markersize=14, label="LQR")
    ratio_ax.axhline(1.0, color="k", lw=0.8)
    ratio_ax.set_yscale("log")
    ratio_ax.set_ylabel("60-s return / LQR's (median over seeds)")
    held_ax.set_ylabel("held fraction")
    held_ax.set_ylim(-0.05, 1.05)
    held_ax.set_xticks(x, conditions, rotation=35, ha="right")
    ratio_ax.legend(fontsize=8)
    held_ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "results.png", dpi=90)
    plt.close(fig)


def trained_runs(store: Path) -> dict[tuple[str, int], Path]:
    """The completed train-ac runs of a store, by (preset file name, seed), as run.json's argv and seed say."""
    found: dict[tuple[str, int], Path] = {}
    for info_path in sorted((store / "train-ac").glob("*/run.json")):
        run = Run(info_path.parent)
        info = run.info()
        if info.get("status") != "completed" or run.preset() is None:
            continue
        found[(run.preset(), int(info["seed"]))] = info_path.parent
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=list(PRESETS))
    parser.add_argument("--seeds", default="1000-1009")
    parser.add_argument("--draws", type=int, default=20)
    parser.add_argument("--horizon", type=float, default=60.0)
    parser.add_argument("--conditions", nargs="+", default=list(CONDITIONS))
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "robustness")
    parser.add_argument("--report-only", action="store_true", help="write the tables from partial.jsonl, run nothing")
    parser.add_argument("--trained", type=Path,
                        help="a run store whose completed train-ac runs (by preset and seed) are evaluated instead of trained")
    args = parser.parse_args()
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as error:
        parser.error(str(error))
    missing = [p for p in args.presets if not (REPO / "configs" / p).is_file()]
    unknown = [c for c in args.conditions if c not in CONDITIONS]
    if missing or unknown or args.draws < 1:
        parser.error(f"unknown presets {missing}, conditions {unknown} or --draws {args.draws} below 1")
    if not 0 < args.horizon <= 3600:
        parser.error(f"--horizon {args.horizon}: seconds in (0, 3600]")
    if args.trained is not None and not (args.trained / "train-ac").is_dir():
        parser.error(f"--trained {args.trained}: no train-ac runs there")
    if not args.report_only:
        for preset in args.presets:  # what train-ac would refuse, before an hour of work
            check_train_ac(REPO / "configs" / preset, [], seed=seeds[-1])
    args.out.mkdir(parents=True, exist_ok=True)
    partial = args.out / "partial.jsonl"
    records = load_partial(partial)
    if args.report_only:
        write_results(args.out, records)
        return
    done = {(r["preset"], r["seed"], r["condition"]) for r in records}
    existing = trained_runs(args.trained) if args.trained else {}
    with tempfile.TemporaryDirectory() as scratch:
        runs = Path(scratch)
        for preset in args.presets:
            for seed in seeds:
                todo = [c for c in args.conditions if (preset, seed, c) not in done]
                if not todo:
                    continue
                trained = existing.get((preset, seed))
                if trained is None:
                    segctl(runs, "train-ac", "--config", str(REPO / "configs" / preset), "--seed", str(seed))
                    trained = newest(runs, "train-ac")
                for condition in todo:
                    overrides = [item for o in CONDITIONS[condition] for item in ("--set", o)]
                    segctl(runs, "evaluate", str(trained), "--horizon", str(args.horizon), "--plant-draws",
                           str(args.draws if CONDITIONS[condition] else 1), "--set", "random_starts=0", *overrides)
                    summary = json.loads((newest(runs, "evaluate") / "summary.json").read_text())
                    record = {"preset": preset, "seed": seed, "condition": condition,
                              **{figure: summary[figure] for figure in FIGURES}}
                    with partial.open("a") as handle:
                        handle.write(json.dumps(record) + "\n")
                    records.append(record)
                    write_results(args.out, records)
                    print(preset, seed, condition, json.dumps({f: record[f] for f in FIGURES[:3]}), flush=True)


if __name__ == "__main__":
    main()
