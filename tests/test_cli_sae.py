"""`segctl train-sae` and `segctl evaluate <train-sae run>` through the real CLI, and bad data."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import CONFIGS, assert_input_error, run_dirs, setup_run

FAST = ["--config", CONFIGS / "sae.toml", "--set", "finetune.iterations=3", "--set", "pretrain.iterations=[1,1,1]"]


@pytest.fixture
def collected(runs_dir: Path) -> tuple[str, str]:
    train = setup_run(runs_dir, "collect", "--config", CONFIGS / "collect.toml", "--set", "duration=4")
    validation = setup_run(runs_dir, "collect", "--config", CONFIGS / "collect-chirp.toml", "--set", "duration=4")
    return train.name, validation.name


def test_train_sae_and_evaluate(segctl, runs_dir: Path, collected: tuple[str, str]) -> None:
    train, validation = collected
    printed = segctl("train-sae", "--data", train, "--validation", validation, *FAST, check=True).stdout
    (run,) = run_dirs(runs_dir, "train-sae")
    summary = json.loads((run / "summary.json").read_text())
    assert_per_variable_printed(printed, "validation data", summary["validation_per_variable"],
                                summary["pca3_validation_per_variable"])
    assert_per_variable_printed(printed, "training data", summary["per_variable"], summary["pca3_train_per_variable"])
    for key in ("train_mse", "validation_mse", "pca3_train_mse", "pca3_validation_mse", "seconds"):
        assert np.isfinite(summary[key]), key
    assert set(summary["per_variable"]) == {"alpha", "beta", "alpha_dot", "beta_dot"}
    ratio = summary["validation_mse"] / summary["pca3_validation_mse"]
    verdict = "PCA-3's validation error: the code learned" if ratio > 1 else "below PCA-3's validation error"
    assert verdict in summary["validation_against_pca3"]
    assert f"{max(ratio, 1 / ratio):.3g}x" in summary["validation_against_pca3"]
    assert {"rms", "r2"} <= summary["per_variable"]["alpha"].keys()
    assert len(summary["code_ranges"]) == 3 and {"min", "max", "p01", "p99"} <= summary["code_ranges"][0].keys()
    phases = {json.loads(line)["phase"] for line in (run / "metrics.jsonl").read_text().splitlines()}
    assert phases == {"pretrain-1", "pretrain-2", "pretrain-3", "finetune"}
    info = json.loads((run / "run.json").read_text())
    assert info["parents"] == [train, validation]

    printed = segctl("evaluate", run.name, "--data", validation, check=True).stdout
    (evaluation,) = run_dirs(runs_dir, "evaluate")
    result = json.loads((evaluation / "summary.json").read_text())
    assert_per_variable_printed(printed, "data", result["per_variable"], result["pca3_per_variable"])
    assert result["mse"] == pytest.approx(summary["validation_mse"])
    assert set(result["probe_r2"]) == {"alpha", "beta", "alpha_dot", "beta_dot"}
    assert result["samples"] == 4000


def assert_per_variable_printed(printed: str, title: str, code: dict, pca: dict) -> None:
    """The command printed R^2 and rms of each variable, the code's beside PCA-3's, under `title`."""
    assert f"reconstruction of the {title}, per variable" in printed
    for variable in ("alpha", "beta", "alpha_dot", "beta_dot"):
        figures = ["-" if value is None else f"{value:.4g}"  # R^2 is None for a variable that did not vary
                   for value in (code[variable]["r2"], pca[variable]["r2"], code[variable]["rms"], pca[variable]["rms"])]
        cells = r"[\s│]+"  # between a table's cells
        assert re.search(rf"{variable}{cells}" + cells.join(map(re.escape, figures)), printed), (variable, figures)


def write_h5(path: Path, **datasets: np.ndarray) -> Path:
    with h5py.File(path, "w") as handle:
        for name, values in datasets.items():
            handle.create_dataset(name, data=values)
    return path


def bad_files(tmp: Path) -> list[tuple[str, str]]:
    good_time = np.arange(10) * 0.001
    nan_state = np.zeros((10, 4))
    nan_state[3, 2] = np.nan
    truncated = tmp / "truncated.h5"
    write_h5(truncated, time=good_time, state=np.zeros((10, 4)))
    truncated.write_bytes(truncated.read_bytes()[:300])
    (tmp / "text.h5").write_text("not hdf5 at all")
    return [
        (str(tmp / "missing.h5"), "not found"),
        (str(tmp / "text.h5"), "not a readable HDF5"),
        (str(truncated), "not a readable HDF5"),
        (str(write_h5(tmp / "nostate.h5", time=good_time)), "no 'state' dataset"),
        (str(write_h5(tmp / "columns.h5", time=good_time, state=np.zeros((10, 3)))), "must have 4 columns"),
        (str(write_h5(tmp / "nan.h5", time=good_time, state=nan_state)), "non-finite"),
        (str(write_h5(tmp / "inf.h5", time=good_time, state=np.full((10, 4), np.inf))), "non-finite"),
    ]


def test_bad_data_files_exit_2(segctl, segctl_in_process, runs_dir: Path, tmp_path: Path) -> None:
    for index, (path, message) in enumerate(bad_files(tmp_path)):
        run = segctl if index == 0 else segctl_in_process  # one through the real command line
        result = run("train-sae", "--data", path, *FAST)
        assert_input_error(result, message)
    assert not run_dirs(runs_dir, "train-sae")


@pytest.mark.parametrize(("override", "message"), [
    ("layers=[3, 10, 2]", "must start with the state dimension 4"),
    ("layers=[4, 10, 6]", "code size 6 is larger than the input"),
    ("pretrain.iterations=[1]", "pretrain.iterations needs 3 entries"),
])
def test_bad_architecture_exits_2(refusing, runs_dir: Path, collected: tuple[str, str], override: str,
                                  message: str) -> None:
    result = refusing("train-sae", "--data", collected[0], *FAST, "--set", override)
    assert_input_error(result, message)
    assert not run_dirs(runs_dir, "train-sae")


def test_data_from_the_wrong_command(segctl, runs_dir: Path) -> None:
    run = setup_run(runs_dir, "train-ac", "--set", "trials=1")
    result = segctl("train-sae", "--data", run.name)
    assert_input_error(result, "is a train-ac run; expected collect")
    assert segctl("train-sae").returncode == 2


def test_corrupt_model_file_gives_a_clear_error(segctl, runs_dir: Path, collected: tuple[str, str]) -> None:
    run = setup_run(runs_dir, "train-sae", "--data", collected[0], *FAST)
    (run / "model.pt").write_bytes(b"PK\x03\x04 corrupt")
    result = segctl("evaluate", run.name, "--data", collected[1])
    assert_input_error(result, "corrupt or not a plain state_dict")


def test_validation_verdict_against_pca3() -> None:
    from segctl.jobs.train_sae import against_pca3

    assert against_pca3(0.105, 0.0191).startswith("5.5x PCA-3's validation error: the code learned from these data does not")
    assert against_pca3(0.000226, 0.00155) == "6.86x below PCA-3's validation error"
