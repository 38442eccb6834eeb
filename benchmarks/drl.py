"""Actor-critic on the encoded state (issue 5 targets), 5 seeds.

    .venv/bin/python benchmarks/drl.py              # drl.toml with the shipped encoder presets
    .venv/bin/python benchmarks/drl.py --thesis     # also drl-thesis.toml with a sae-thesis encoder

The chain collect-wide -> train-sae (sae-wide) -> train-ac --encoder (drl) -> evaluate
runs through the real CLI once and is timed; the other seeds reuse the same encoder.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import tempfile
import time
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO, newest, segctl  # noqa: E402


def learn(runs: Path, preset: str, encoder: str, seeds: int) -> list[dict]:
    results = []
    for seed in range(seeds):
        segctl(runs, "train-ac", "--config", str(REPO / "configs" / preset), "--encoder", encoder, "--seed", str(seed))
        run = newest(runs, "train-ac")
        summary = json.loads((run / "summary.json").read_text())
        segctl(runs, "evaluate", run.name)
        evaluation = json.loads((newest(runs, "evaluate") / "summary.json").read_text())
        results.append({"seed": seed, **{k: summary[k] for k in ("first_balanced_trial", "final_greedy_return", "ms_per_trial")},
                        "lqr_return": evaluation["lqr_return"], "success_rate": evaluation["success_rate"]})
    return results


def report(name: str, results: list[dict], budget: int) -> None:
    balanced = [r for r in results if r["first_balanced_trial"] is not None and r["first_balanced_trial"] <= budget]
    for r in results:
        print(f"  seed {r['seed']}: first balanced {r['first_balanced_trial']}, final greedy return {r['final_greedy_return']:.1f} "
              f"(LQR {r['lqr_return']:.1f}), {r['ms_per_trial']:.2f} ms/trial, success rate {r['success_rate']:.2f}")
    final = statistics.median(r["final_greedy_return"] for r in results)
    print(f"{name}: balanced by trial {budget} in {len(balanced)}/{len(results)}; median final greedy return {final:.1f} "
          f"(LQR {results[0]['lqr_return']:.1f}, ratio {final / results[0]['lqr_return']:.2f}); "
          f"median {statistics.median(r['ms_per_trial'] for r in results):.2f} ms/trial")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--thesis", action="store_true")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    output: dict = {}
    with tempfile.TemporaryDirectory() as folder:
        runs = Path(folder)
        started = time.perf_counter()
        segctl(runs, "collect", "--config", str(REPO / "configs/collect-wide.toml"))
        wide = newest(runs, "collect").name
        segctl(runs, "train-sae", "--data", wide, "--config", str(REPO / "configs/sae-wide.toml"))
        encoder = newest(runs, "train-sae").name
        drl = learn(runs, "drl.toml", encoder, 1)
        chain = time.perf_counter() - started
        drl += learn(runs, "drl.toml", encoder, args.seeds)[1:]
        print(f"chain collect-wide -> train-sae -> train-ac --encoder -> evaluate: {chain:.0f} s")
        report("drl.toml", drl, 500)
        output.update(chain_seconds=chain, drl=drl)
        segctl(runs, "train-ac", "--config", str(REPO / "configs/ac-link-wheel.toml"), "--set", "trials=100")
        link_wheel_ms = json.loads((newest(runs, "train-ac") / "summary.json").read_text())["ms_per_trial"]
        print(f"27,000-RBF link + wheel run without encoder: {link_wheel_ms:.2f} ms/trial")
        output["link_wheel_ms_per_trial"] = link_wheel_ms
        if args.thesis:
            segctl(runs, "collect", "--config", str(REPO / "configs/collect.toml"))
            started = time.perf_counter()
            segctl(runs, "train-sae", "--data", newest(runs, "collect").name, "--config", str(REPO / "configs/sae-thesis.toml"))
            sae_seconds = time.perf_counter() - started
            peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
            sae_summary = json.loads((newest(runs, "train-sae") / "summary.json").read_text())
            print(f"sae-thesis: {sae_seconds:.0f} s for the command ({sae_summary['seconds']:.0f} s training), "
                  f"peak RSS of the largest child {peak_mb:.0f} MB, train mse {sae_summary['train_mse']:.4g} "
                  f"(PCA-3 {sae_summary['pca3_train_mse']:.4g}), alpha R2 {sae_summary['per_variable']['alpha']['r2']:.4f}")
            output["sae_thesis"] = {"command_seconds": sae_seconds, "training_seconds": sae_summary["seconds"],
                                    "peak_rss_mb": peak_mb, "train_mse": sae_summary["train_mse"],
                                    "pca3_train_mse": sae_summary["pca3_train_mse"]}
            thesis = learn(runs, "drl-thesis.toml", newest(runs, "train-sae").name, args.seeds)
            report("drl-thesis.toml", thesis, 500)
            output["drl_thesis"] = thesis
    if args.json:
        args.json.write_text(json.dumps(output, indent=2))


if __name__ == "__main__":
    main()
