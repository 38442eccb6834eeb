"""`segctl report` over runs of every kind, through the real CLI."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIGS, REPO, assert_input_error, run_dirs, setup_run

from segctl.runs import RunLock

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def cli(runs_dir: Path, *args: object, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs_dir)}
    result = subprocess.run([sys.executable, "-m", "segctl.cli", *map(str, args)], capture_output=True, text=True,
                            env=env, cwd=REPO, timeout=300)
    if check and result.returncode != 0:
        raise AssertionError(result.stderr)
    return result


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("report") / "runs"
    train = setup_run(runs, "collect", "--set", "duration=2").name
    chirp = setup_run(runs, "collect", "--config", CONFIGS / "collect-chirp.toml", "--set", "duration=2").name
    encoder = setup_run(runs, "train-sae", "--data", train, "--validation", chirp, "--config", CONFIGS / "sae.toml",
                        "--set", "finetune.iterations=2", "--set", "pretrain.iterations=[1,1,1]")
    for seed in (0, 1):
        setup_run(runs, "train-ac", "--config", CONFIGS / "ac-link.toml", "--set", "trials=10", "--seed", seed)
    setup_run(runs, "evaluate", "latest", "--set", "random_starts=2")
    setup_run(runs, "evaluate", encoder.name, "--data", chirp)
    return runs


def all_runs(runs: Path) -> list[Path]:
    return [p for command in ("collect", "train-sae", "train-ac", "evaluate") for p in run_dirs(runs, command)]


def test_report_over_every_kind_of_run(store: Path) -> None:
    targets = all_runs(store)
    result = cli(store, "report", *(p.name for p in targets))
    page = Path(result.stdout.strip().splitlines()[-1])
    assert page.name == "index.html" and page.exists()
    text = page.read_text()
    summary = json.loads((page.parent / "summary.json").read_text())
    assert summary["figures"] >= 12
    images = sorted(p.name for p in page.parent.glob("*.png"))
    assert images == sorted(summary["figure_files"])
    for name in images:
        assert (page.parent / name).read_bytes()[:8] == PNG_MAGIC, name
        assert f'src="{name}"' in text, name
    for run in targets:
        assert run.name in text
    learner = json.loads((run_dirs(store, "train-ac")[0] / "summary.json").read_text())
    assert f"{learner['final_greedy_return']:.6g}" in text  # the summary table holds the values
    collected = json.loads((run_dirs(store, "collect")[0] / "summary.json").read_text())
    assert f"{collected['tracking_rms']:.6g}" in text
    assert "group0-median.png" in images  # two train-ac runs share a config: a median curve
    assert any(name.endswith("-validation-alpha.png") for name in images)  # the chirp's alpha, code and PCA-3
    assert "median and spread over 2 runs" in text
    comparison = text[text.index("Comparison of train-ac runs"):text.index('<h2 id="run-0"')]
    assert "return / LQR&#x27;s" in comparison and "first_balanced_trial" in comparison
    assert ".toml</td>" in comparison  # each learner named by its preset
    assert "Figure 3.3" in text and "Figure 4.4" in text


def test_report_on_failed_and_running_runs(store: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    shutil.copytree(store, runs)
    learner = run_dirs(runs, "train-ac")[0]
    info = json.loads((learner / "run.json").read_text())
    info.update(status="failed", error="non-finite values at trial 7")
    (learner / "run.json").write_text(json.dumps(info))
    other = run_dirs(runs, "train-ac")[1]
    (other / "summary.json").unlink()
    info = json.loads((other / "run.json").read_text())
    info.update(status="running", pid=os.getpid())
    (other / "run.json").write_text(json.dumps(info))
    lock = RunLock(other).acquire(other.name)  # held, as by the live process that runs it
    result = cli(runs, "report", learner.name, other.name)
    lock.release()
    text = Path(result.stdout.strip().splitlines()[-1]).read_text()
    assert "<b>failed</b>" in text and "non-finite values at trial 7" in text
    assert "<b>running</b>" in text and "(no summary yet)" in text


def test_missing_run_exits_2(store: Path) -> None:
    result = cli(store, "report", "no-such-run", check=False)
    assert_input_error(result, "no-such-run")


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


# CI installs chromium (.ci/run) and must run this test: it is skipped only elsewhere
@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"),
                    reason="Debian's chromium is not installed (apt-get install chromium)")
def test_every_image_loads_in_headless_chromium(store: Path, tmp_path: Path) -> None:
    result = cli(store, "report", *(p.name for p in all_runs(store)))
    page = Path(result.stdout.strip().splitlines()[-1])
    probe = page.parent / "probe.html"
    probe.write_text(page.read_text().replace(
        "</body>",
        "<script>window.onload=()=>{const bad=[...document.images].filter(i=>!(i.complete&&i.naturalWidth>0));"
        "document.title='images:'+document.images.length+':broken:'+bad.length;}</script></body>"))
    dom = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
         "--virtual-time-budget=5000", "--dump-dom", probe.as_uri()],
        capture_output=True, text=True, timeout=120,
    ).stdout
    title = dom.split("<title>")[1].split("</title>")[0]
    count, broken = int(title.split(":")[1]), int(title.split(":")[3])
    assert count >= 12 and broken == 0, title
