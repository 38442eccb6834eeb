"""A learner is one registration: a toy learner written here trains, resumes, evaluates and reports
through the real CLI (in process) without a change to segctl's files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, assert_input_error, in_process, run_dirs
from pydantic import BaseModel, ConfigDict, Field

from segctl.config import TrainAcConfig, validate_config
from segctl.errors import InputError
from segctl.memory import Need
from segctl.rl.learners import BetweenTrials, Learner, learner_colour, learner_for, register, unregister
from segctl.rl.training import Trainer, learner_settings


class AveragingOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    average_rate: float = Field(0.5, gt=0, le=1)
    shrink_draws: int = Field(1, ge=0)


def averaging_arrays(config: TrainAcConfig) -> dict[str, tuple[int, ...]]:
    return {"actor_average": (config.features.size,)}


def averaging_step(interval: BetweenTrials) -> dict[str, float]:
    """Polyak-average the actor into its own array, then pull the actor a random bit towards it."""
    options = learner_for("toy-averaging").parsed_options(interval.config)
    average, actor = interval.learner.arrays["actor_average"], interval.learner.actor
    average += options.average_rate * (actor - average)
    for _ in range(options.shrink_draws):  # uses the trainer's generator: resume must restore it
        actor += interval.rng.uniform(0.0, 0.1) * (average - actor)
    return {"average_norm": float(np.linalg.norm(average))}


def averaging_check(config: TrainAcConfig) -> None:
    if config.replay.updates:
        raise ValueError("toy-averaging replays nothing")


TOY = Learner(
    name="toy-averaging",
    description="a test's learner: Algorithm 1 plus a Polyak-averaged actor",
    colour="tab:purple",
    options=AveragingOptions,
    check=averaging_check,
    arrays=averaging_arrays,
    memory=lambda config: [Need("features.counts (toy average)", 2.0 * 8 * config.features.size, "an average")],
    between_trials=averaging_step,
)
TOY_RUN = ["--config", CONFIGS / "ac-link.toml", "--set", "learning.algorithm=toy-averaging",
           "--set", "learner.average_rate=0.25", "--set", "eval_every=2", "--set", "checkpoint_every=2"]


@pytest.fixture
def toy_learner():
    register(TOY)
    yield TOY
    unregister(TOY.name)


def records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_toy_learner_trains_resumes_evaluates_and_reports(toy_learner, runs_dir: Path) -> None:
    assert in_process(runs_dir, "train-ac", *TOY_RUN, "--set", "trials=4").returncode == 0
    (extended,) = run_dirs(runs_dir, "train-ac")
    checkpoint = np.load(extended / "checkpoint.npz", allow_pickle=False)
    assert checkpoint["actor_average"].shape == (900,) and np.abs(checkpoint["actor_average"]).sum() > 0
    result = in_process(runs_dir, "train-ac", "--resume", extended.name, "--set", "trials=8")
    assert result.returncode == 0, result.stderr
    assert in_process(runs_dir, "train-ac", *TOY_RUN, "--set", "trials=8").returncode == 0
    straight = next(p for p in run_dirs(runs_dir, "train-ac") if p != extended)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seconds"} for r in rs]
    assert strip(records(extended)) == strip(records(straight))
    assert all("average_norm" in r for r in records(straight))
    final = [np.load(p / "checkpoint.npz", allow_pickle=False) for p in (extended, straight)]
    np.testing.assert_array_equal(final[0]["actor_average"], final[1]["actor_average"])
    np.testing.assert_array_equal(final[0]["actor"], final[1]["actor"])

    assert in_process(runs_dir, "evaluate", straight.name, "--set", "random_starts=2").returncode == 0
    assert in_process(runs_dir, "report", extended.name, straight.name).returncode == 0
    assert learner_colour("toy-averaging") == "tab:purple"


def test_toy_learner_is_refused_with_its_own_messages(toy_learner, runs_dir: Path) -> None:
    bad_option = in_process(runs_dir, "train-ac", *TOY_RUN, "--set", "learner.average_rat=0.1")
    assert_input_error(bad_option, "learner.average_rat: Extra inputs are not permitted")
    out_of_range = in_process(runs_dir, "train-ac", *TOY_RUN, "--set", "learner.average_rate=2")
    assert_input_error(out_of_range, "learner.average_rate: Input should be less than or equal to 1")
    checked = in_process(runs_dir, "train-ac", *TOY_RUN, "--set", "replay.updates=10")
    assert_input_error(checked, "replay.updates > 0 needs a learner that replays")
    assert not run_dirs(runs_dir, "train-ac")


def test_unknown_learner_names_the_table() -> None:
    with pytest.raises(InputError, match=r"'nope' is not a learner; choose from \['ac', 'er-ac', 'mlac'"):
        validate_config(TrainAcConfig, {"learning": {"algorithm": "nope"}})
    with pytest.raises(InputError, match=r"\[learner\] is for a learner's own options; 'ac' has none"):
        validate_config(TrainAcConfig, {"learner": {"average_rate": 0.1}})


def test_learner_arrays_must_be_finite(toy_learner) -> None:
    """A learner whose between-trials work produces NaN stops the run, like a non-finite trial."""
    broken = Learner(name="toy-broken", description="", colour="k", arrays=averaging_arrays,
                     between_trials=lambda interval: interval.learner.arrays["actor_average"].fill(np.nan) or {})
    register(broken)
    try:
        config = validate_config(TrainAcConfig, {"learning": {"algorithm": "toy-broken"}, "trials": 2,
                                                 "trial": {"duration": 0.2}})
        with pytest.raises(FloatingPointError, match="non-finite values in the learner's arrays after trial 1"):
            Trainer(config, learner_settings(config)).next_trial()
    finally:
        unregister("toy-broken")
