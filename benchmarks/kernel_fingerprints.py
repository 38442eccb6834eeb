"""Every train-ac preset's seed-0 run, a baseline commit against the working tree: is behaviour unchanged?

    .venv/bin/python benchmarks/kernel_fingerprints.py --baseline HEAD
    .venv/bin/python benchmarks/kernel_fingerprints.py --baseline 1008a37 --encoder latest --jobs 2 \
        --json benchmarks/results/kernel_fingerprints.json

For each preset (configs/ac-*, er-ac-*, mlac-*, mbac-*; with `--encoder`, the drl* presets on that
train-sae run's code) the whole budget is trained on seed 0, once in the baseline's code (checked out
with `git worktree`) and once in this tree, each in a fresh process. Compared: the first balanced
trial, the final greedy return (to 1e-9, issue 22's bound) and, to the last bit, the sum and the sum
of squares of the final critic and actor. A kernel change that only moves work (issue 22, 23) must
leave every row "same".
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: benchmarks.* from a script
from benchmarks.common import REPO  # noqa: E402

PRESET_GLOBS = ("ac-*.toml", "er-ac-*.toml", "mlac-*.toml", "mbac-*.toml")
ENCODER_GLOB = "drl*.toml"

FINGERPRINT = r"""
import json, sys
from pathlib import Path
import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np
from segctl.config import TrainAcConfig, load_config
from segctl.rl.training import Trainer, build_grid, learner_settings
preset, encoder, runs = sys.argv[1], sys.argv[2], sys.argv[3]
config = load_config(TrainAcConfig, Path(preset), ["seed=0"])
if encoder:
    from segctl.run_inputs import usable_run
    from segctl.encoder import load_encoder
    arrays, ranges = load_encoder(usable_run(Path(runs), encoder, "train-sae"), config)
    settings = learner_settings(config, arrays, build_grid(config, ranges))
else:
    settings = learner_settings(config)
trainer = Trainer(config, settings)
while trainer.trials_done < config.trials:
    trainer.next_trial()
summary = trainer.summary()
critic, actor = trainer.learner.critic, trainer.learner.policy_actor
print(json.dumps({"first_balanced_trial": summary["first_balanced_trial"],
                  "final_greedy_return": summary["final_greedy_return"],
                  "weights": [float(critic.sum()), float((critic ** 2).sum()), float(actor.sum()),
                              float((actor ** 2).sum())],
                  "ms_per_trial": summary["ms_per_trial"]}))
"""


def fingerprint(tree: Path, preset: Path, encoder: str, runs: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", FINGERPRINT, str(preset), encoder, str(runs)], env=env, cwd=tree,
                          capture_output=True, text=True)
    if done.returncode:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def same(old: dict, new: dict) -> bool:
    if "error" in old or "error" in new:
        return False
    returns = old["final_greedy_return"], new["final_greedy_return"]
    return (old["first_balanced_trial"] == new["first_balanced_trial"] and old["weights"] == new["weights"]
            and (returns[0] == returns[1] or abs(returns[0] - returns[1]) <= 1e-9))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", required=True, help="the commit whose behaviour is the reference")
    parser.add_argument("--encoder", default="", help="a train-sae run (id or 'latest'): also the drl* presets")
    parser.add_argument("--runs", type=Path, default=REPO / "runs", help="the run store holding --encoder")
    parser.add_argument("--only", nargs="*", default=[], help="preset file names to run (default: all)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    presets = sorted({p for pattern in PRESET_GLOBS for p in (REPO / "configs").glob(pattern)})
    jobs = [(p, "") for p in presets]
    if args.encoder:
        jobs += [(p, args.encoder) for p in sorted((REPO / "configs").glob(ENCODER_GLOB))]
    if args.only:
        jobs = [(p, e) for p, e in jobs if p.name in args.only]
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as folder:
        baseline = Path(folder) / "baseline"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(baseline), args.baseline],
                       check=True, capture_output=True)
        try:
            def run(job: tuple[Path, str]) -> tuple[str, dict]:
                preset, encoder = job
                relative = preset.relative_to(REPO)
                old = fingerprint(baseline, baseline / relative, encoder, args.runs.resolve())
                new = fingerprint(REPO, preset, encoder, args.runs.resolve())
                verdict = "same" if same(old, new) else "DIFFERENT"
                print(f"{preset.name:26s} {verdict:9s} first balanced {old.get('first_balanced_trial')} -> "
                      f"{new.get('first_balanced_trial')}, final return {old.get('final_greedy_return')} -> "
                      f"{new.get('final_greedy_return')}{'  ' + str(old.get('error') or new.get('error')) if verdict != 'same' else ''}",
                      flush=True)
                return preset.name, {"baseline": old, "candidate": new, "same": verdict == "same"}

            with ThreadPoolExecutor(max_workers=args.jobs) as pool:
                rows = dict(pool.map(run, jobs))
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(baseline)], check=False,
                           capture_output=True)
    different = [name for name, row in rows.items() if not row["same"]]
    print(f"{len(rows) - len(different)} of {len(rows)} presets unchanged" + (f"; changed: {different}" if different else ""))
    if args.json:
        args.json.write_text(json.dumps({"baseline": args.baseline, "encoder": args.encoder, "presets": rows},
                                        indent=2) + "\n")
    sys.exit(1 if different else 0)


if __name__ == "__main__":
    main()
