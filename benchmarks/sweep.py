"""The sweep's own cost and what it found (issue 12 targets).

    .venv/bin/python benchmarks/sweep.py <sweep run directory>

Overhead: the search's wall-clock seconds against (sum of its tuning learners' own learning
seconds) / workers, from the same run (target: within 1.2x). Findings: each front member's
tuning-seed and hold-out-seed figures (median, IQM, 95 % bootstrap CI of the IQM).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import refuse  # noqa: E402

from segctl.errors import InputError  # noqa: E402
from segctl.files import read_json  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="a completed sweep run's directory (runs/sweep/<id>)")
    sweep = parser.parse_args().sweep
    try:
        report(sweep)
    except InputError as error:
        refuse(str(error))
    except KeyError as error:
        refuse(f"{sweep}: a summary or run without {error} (not a completed segctl sweep?)")


def report(sweep: Path) -> None:
    summary = read_json(sweep / "summary.json", "sweep summary")
    store = sweep.parent.parent / "train-ac"
    if not store.is_dir():
        raise InputError(f"no train-ac runs beside {sweep} ({store} is missing)")
    holdout_runs = {r for m in summary["front"] if m["holdout"] for r in m["holdout"]["runs"]}
    learning = evaluation = 0.0
    runs = 0
    for path in store.iterdir():
        info = read_json(path / "run.json", "run record")
        if sweep.name not in info["parents"] or path.name in holdout_runs or not (path / "summary.json").exists():
            continue
        figures = read_json(path / "summary.json", "run summary")
        learning += figures["ms_per_trial"] * figures["trials"] / 1000.0
        evaluation += figures.get("evaluation_seconds", 0.0)
        runs += 1
    workers = summary["workers"]
    ideal = learning / workers
    print(f"{sweep.name}: {summary['configurations']} configurations, {runs} tuning runs, {workers} workers")
    print(f"  search wall-clock {summary['search_seconds']:.1f} s; learners' own seconds {learning:.1f} s "
          f"(/ {workers} = {ideal:.1f} s); ratio {summary['search_seconds'] / ideal:.2f} (target <= 1.2)")
    if evaluation:
        with_greedy = (learning + evaluation) / workers
        print(f"  with their greedy evaluations ({evaluation:.1f} s): ratio {summary['search_seconds'] / with_greedy:.2f}")
    for member in summary["front"]:
        print(f"  trial {member['trial']}: {' '.join(member['overrides'])}")
        for part in ("tuning", "holdout"):
            figures = member[part]
            if not figures:
                continue
            for name in ("first_balanced_trial", "return_ratio"):
                stats = figures[name]
                print(f"    {part:8s} {name:22s} median {stats['median']:.4g}  IQM {stats['iqm']:.4g}  "
                      f"95% CI {stats['iqm_ci95']}  (n={stats['n']}, balanced {figures['balanced_seeds']})")


if __name__ == "__main__":
    main()
