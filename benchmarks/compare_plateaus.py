"""Whether a peer that did not balance had stopped improving: its best greedy |return| in the first
three quarters of its evaluations against the best in the last quarter, per run.

    .venv/bin/python benchmarks/compare_plateaus.py [benchmarks/results/compare/partial.jsonl] [--task link]

A run that is still improving has a clearly lower best in its last quarter; one that has
stopped has about the same or a higher one. docs/peers.md's comparison quotes these figures for
the deep-RL peers on link-only, the task where none balanced for good.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.compare import PEERS, load_partial  # noqa: E402


def plateau(returns: list[float]) -> tuple[float, float]:
    """(best |return| over the first three quarters, best over the last quarter) of one run."""
    split = int(len(returns) * 0.75)
    if split < 1 or split >= len(returns):
        raise ValueError(f"a run needs at least 2 evaluations to split, got {len(returns)}")
    magnitudes = [abs(r) for r in returns]
    return min(magnitudes[:split]), min(magnitudes[split:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("partial", nargs="?", type=Path, default=REPO / "benchmarks/results/compare/partial.jsonl")
    parser.add_argument("--task", default="link")
    args = parser.parse_args()
    for (method, task, seed, *_), (*_, result) in sorted(load_partial(args.partial).items()):
        if task != args.task or method not in PEERS or len(result["evaluations"]) < 2:
            continue
        early, late = plateau([e[2] for e in result["evaluations"]])
        print(f"{method:12s} {task:10s} seed {seed}: {len(result['evaluations']):4d} evaluations, best |return| "
              f"{early:9.1f} in the first three quarters, {late:9.1f} in the last ({late / early:.2f}x)")


if __name__ == "__main__":
    main()
