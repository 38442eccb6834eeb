"""The thesis's Tables 4.1 to 4.3, rerun: every structure with its listed iterations, on
collect.toml's data, its final error beside the thesis's.

    .venv/bin/python benchmarks/research/sae_tables.py                  # every row (hours on 2 cores)
    .venv/bin/python benchmarks/research/sae_tables.py --rows 4-3-4 800 # some rows
    .venv/bin/python benchmarks/research/sae_tables.py --report         # the table from what is done

Each row is sae-thesis.toml (sigmoid hidden units, raw unnormalised states, full-batch
gradient descent, learning rate 1e-4 as in Table 4.4) with the row's layers and
iterations. A long row checkpoints every 10 iterations to --work and continues from its
checkpoint when the script is started again; each finished row is one line of
benchmarks/results/sae_tables/partial.jsonl, so a stopped run keeps what it did.

What is compared: the thesis's "final error" is its toolbox's figure (van der Maaten's
Matlab Toolbox for Dimensionality Reduction, backprop.m prints sum((T - reconX)^2) / n:
the squared error summed over the 4 variables, averaged over samples) on its own
training data (a reference it does not give, its Figure 4.1). segctl's figure is the last
fine-tuning iteration's cost in raw units, in that same form (4 x the element mean), and
as Eq. 2.2.30's (1/m) sum 1/2 ||x^ - x||^2 (2 x the element mean). Standardised MSEs on the
training data and on the chirp (collect-chirp.toml), with PCA-3's, put the rows on the
scale segctl's other figures use. The toolbox fine-tunes differently (mini-batches of
n / 100 samples, each minimised by conjugate gradients with 3 line searches, so one of its
iterations is about 100 x 3 line searches; segctl's thesis preset takes one full-batch
gradient step of 1e-4 per iteration, Table 4.4's rate).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from benchmarks.common import newest, segctl  # noqa: E402
ROWS: list[tuple[str, str, list[int], list[int], int, float]] = [
    ("4-3-4", "4.1", [4, 3], [130], 200, 0.67629),
    ("4-50-100-3", "4.1, 4.2", [4, 50, 100, 3], [120, 200, 150], 200, 56.5727),
    ("4-100-200-400-3", "4.1", [4, 100, 200, 400, 3], [96, 130, 150, 120], 200, 59.4195),
    ("4-800-3", "4.3", [4, 800, 3], [130, 200], 200, 1.0121),
    ("4-1500-3", "4.3", [4, 1500, 3], [96, 130], 200, 0.77594),
    ("4-5000-3 (130/130)", "4.1", [4, 5000, 3], [130, 130], 200, 0.48066),
    ("4-5000-3 (115/130)", "4.3", [4, 5000, 3], [115, 130], 200, 0.48066),
    ("4-6000-3", "4.3", [4, 6000, 3], [115, 150], 230, 0.47232),
    ("4-7000-3", "4.3", [4, 7000, 3], [115, 150], 200, 0.44491),
    ("4-10000-3", "4.3, 4.4", [4, 10000, 3], [120, 156], 151, 0.36524),
    ("4-3000-300-3", "4.2", [4, 3000, 300, 3], [103, 109, 160], 2000, 1.0291),
    ("4-500-5000-3", "4.2", [4, 500, 5000, 3], [115, 90, 130], 2000, 1.1663),
]
OUT = REPO / "benchmarks" / "results" / "sae_tables"
# "thesis": sae-thesis.toml as it is (one full-batch gradient step of 1e-4 per iteration);
# "minibatch-adam": the same rows and iterations with the toolbox's mini-batches (n / 100 = 200
# samples, so 100 updates an iteration) and an optimiser that converges (Adam, 1e-3) in place of
# its 3 conjugate-gradient line searches per mini-batch: the same passes over the data as GD.
VARIANTS = {
    "thesis": [],
    "minibatch-adam": ["batch_size=200", "chunk_size=200", "pretrain.optimiser='adam'", "pretrain.learning_rate=1e-3",
                       "finetune.optimiser='adam'", "finetune.learning_rate=1e-3"],
}


def structure(layers: list[int]) -> str:
    return "-".join(map(str, layers + layers[-2::-1]))


def data_files(work: Path) -> tuple[Path, Path]:
    """collect.toml's and collect-chirp.toml's data, collected once into the work store."""
    store = work / "runs"
    found = {}
    for preset in ("collect", "collect-chirp"):
        marker = work / f"{preset}.path"
        if not marker.exists() or not Path(marker.read_text()).is_file():
            segctl(store, "collect", "--config", str(REPO / "configs" / f"{preset}.toml"))
            marker.write_text(str(newest(store, "collect") / "data.h5"))
        found[preset] = Path(marker.read_text())
    return found["collect"], found["collect-chirp"]


def checkpoint_path(work: Path, row_key: str) -> Path:
    return work / "checkpoints" / (row_key.replace(" ", "_").replace("/", "-") + ".pt")


def progress(work: Path, row_key: str, total: int) -> str:
    """Where an unfinished row stands, from its checkpoint: 'not run yet' when it has none."""
    file = checkpoint_path(work, row_key)
    if not file.exists():
        return "not run yet"
    from segctl.files import load_torch

    state = load_torch(file, "checkpoint")
    losses = state.get("last_losses", {})
    phase = "finetune" if "finetune" in losses else max(losses, default="")
    last = f"; last {phase} loss, toolbox's form, {4 * losses[phase]:.4g}" if phase else ""
    return f"unfinished: {int(state['records'])} of {total} iterations{last}"


def run_row(row: tuple[str, str, list[int], list[int], int, float], work: Path, threads: int,
            variant: str = "thesis") -> dict[str, Any]:
    import torch

    from segctl.config import SaeConfig, load_config
    from segctl.data import training_states
    from segctl.files import load_torch, write_torch_atomic
    from segctl.sae.metrics import Pca, Standardiser, reconstruction_figures
    from segctl.sae.train import train_sae

    torch.set_num_threads(threads)
    label, tables, layers, pretrain, finetune, thesis_error = row
    train_path, chirp_path = data_files(work)
    train, chirp = training_states(train_path), training_states(chirp_path)
    overrides = [f"layers={layers}", f"pretrain.iterations={pretrain}", f"finetune.iterations={finetune}", *VARIANTS[variant]]
    config = load_config(SaeConfig, REPO / "configs" / "sae-thesis.toml", overrides, None, None)
    checkpoint_file = checkpoint_path(work, key(label, variant))
    checkpoint_file.parent.mkdir(parents=True, exist_ok=True)
    resume = load_torch(checkpoint_file, "checkpoint") if checkpoint_file.exists() else None
    losses: dict[str, float] = dict(resume.get("last_losses", {})) if resume else {}
    seconds = float(resume.get("seconds", 0.0)) if resume else 0.0
    started = time.perf_counter()

    def on_iteration(record: dict[str, Any]) -> None:
        losses[record["phase"]] = record["loss"]
        if record["iteration"] % 10 == 0:
            print(f"  {label}: {record['phase']} {record['iteration']} loss {record['loss']:.5g}", flush=True)

    def on_checkpoint(state: dict[str, Any]) -> None:
        state = {**state, "last_losses": dict(losses), "seconds": seconds + time.perf_counter() - started}
        write_torch_atomic(checkpoint_file, state)

    model = train_sae(train, config, on_iteration, on_checkpoint, resume)
    seconds += time.perf_counter() - started
    standardiser = Standardiser.fit(train)
    pca = Pca.fit(train)
    final = losses["finetune"]
    figures = {name: reconstruction_figures(states, model.reconstruct(states), standardiser)
               for name, states in (("train", train), ("chirp", chirp))}
    baseline = {name: reconstruction_figures(states, pca.reconstruct(states), standardiser)
                for name, states in (("train", train), ("chirp", chirp))}
    checkpoint_file.unlink(missing_ok=True)
    return {
        "row": key(label, variant), "variant": variant, "tables": tables, "structure": structure(layers), "pretrain_iterations": pretrain,
        "finetune_iterations": finetune, "thesis_final_error": thesis_error,
        # weight decay 0: (1/m) sum 1/2 ||.||^2 = d/2 * mean; the toolbox's sum / n = d * mean
        "final_loss_mean": final, "final_loss_eq_2_2_30": 2.0 * final, "final_loss_toolbox": 4.0 * final,
        "pretrain_final_losses": {k: v for k, v in losses.items() if k != "finetune"},
        "train_mse_standardised": figures["train"]["mse"], "chirp_mse_standardised": figures["chirp"]["mse"],
        "alpha_r2_train": figures["train"]["per_variable"]["alpha"]["r2"],
        "pca3_train_mse_standardised": baseline["train"]["mse"], "pca3_chirp_mse_standardised": baseline["chirp"]["mse"],
        "seconds": seconds, "threads": threads,
    }


def key(label: str, variant: str) -> str:
    return label if variant == "thesis" else f"{label} [{variant}]"


def load_partial(path: Path) -> dict[str, dict[str, Any]]:
    """Finished rows of earlier runs (a torn last line, from a kill, is ignored)."""
    done: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                entry = json.loads(line)
                done[entry["row"]] = entry
            except (ValueError, KeyError, TypeError):
                continue
    return done


def data_scale(work: Path) -> tuple[float, float]:
    """In the toolbox's form: the error of outputting the training data's mean (its total variance) and of
    the best linear 4-3-4 (raw PCA-3, the smallest eigenvalue of the covariance)."""
    import numpy as np

    from segctl.data import training_states

    train = training_states(data_files(work)[0])
    return float(train.var(axis=0).sum()), float(np.linalg.eigvalsh(np.cov(train.T, bias=True))[0])


def table(done: dict[str, dict[str, Any]], variant: str, variance: float, linear_optimum: float, work: Path) -> str:
    lines = [f"Variant {variant!r}:", "",
        ("| structure | table | pre-training / fine-tuning iterations | thesis final error | segctl, toolbox's form | "
         "segctl, Eq. 2.2.30 | segctl / thesis | segctl / data variance | train MSE (std.) | chirp MSE (std.) | seconds |"),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, tables, layers, pretrain, finetune, thesis_error in ROWS:
        r = done.get(key(label, variant))
        iterations = f"{'/'.join(map(str, pretrain))} / {finetune}"
        if r is None:
            status = progress(work, key(label, variant), sum(pretrain) + finetune)
            lines.append(f"| {structure(layers)} | {tables} | {iterations} | {thesis_error:g} | {status} | | | | | | |")
            continue
        lines.append(
            f"| {r['structure']} | {tables} | {iterations} | {thesis_error:g} | {4 * r['final_loss_mean']:.4g} | "
            f"{2 * r['final_loss_mean']:.4g} | {4 * r['final_loss_mean'] / thesis_error:.1f} | "
            f"{4 * r['final_loss_mean'] / variance:.3f} | {r['train_mse_standardised']:.4g} | "
            f"{r['chirp_mse_standardised']:.4g} | {r['seconds']:.0f} |")
    any_row = next((r for r in done.values() if r.get("variant", "thesis") == variant), None)
    if any_row:
        lines.append(f"\nPCA-3 on the same data: train MSE (std.) {any_row['pca3_train_mse_standardised']:.4g}, "
                     f"chirp {any_row['pca3_chirp_mse_standardised']:.4g}. In the toolbox's form, the data's variance "
                     f"(the error of outputting the mean) is {variance:.4g} and the best linear 4-3-4 (raw PCA-3) "
                     f"reaches {linear_optimum:.3g}.")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rows", nargs="*", help="labels or structures to run (default: all not yet done)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--work", type=Path, default=REPO / "benchmarks" / "out" / "sae_tables")
    parser.add_argument("--report", action="store_true", help="only print and write the table")
    parser.add_argument("--variant", choices=sorted(VARIANTS), default="thesis")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    args.work.mkdir(parents=True, exist_ok=True)
    partial = OUT / "partial.jsonl"
    done = load_partial(partial)
    if not args.report:
        wanted = [row for row in ROWS if not args.rows or row[0] in args.rows or row[0].split(" ")[0] in args.rows]
        for row in wanted:
            if key(row[0], args.variant) in done:
                continue
            print(f"{key(row[0], args.variant)}: running", flush=True)
            result = run_row(row, args.work, args.threads, args.variant)
            result["machine"] = {"processor": platform.processor(), "python": platform.python_version()}
            with open(partial, "a") as handle:
                handle.write(json.dumps(result) + "\n")
            done[result["row"]] = result
            print(f"{row[0]}: final {result['final_loss_toolbox']:.4g} (thesis {row[5]:g}), {result['seconds']:.0f} s", flush=True)
    variance, linear_optimum = data_scale(args.work)
    text = "\n\n".join(table(done, variant, variance, linear_optimum, args.work) for variant in VARIANTS
                         if variant == "thesis" or any(r.get("variant") == variant for r in done.values()))
    (OUT / "results.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
