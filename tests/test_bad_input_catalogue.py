"""The bad-input catalogue: every subcommand against bad input.

Each entry must exit with its code (2: usage or input, 1: runtime), name the problem
on stderr without a traceback, and leave no run marked `running`. Refusals (exit 2) are
checked in-process through the same Typer app (one interpreter, the kernels loaded once);
every REAL_CLI_EVERY-th of them, and every runtime failure, through the real command line.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import CONFIGS, REPO, assert_input_error, in_process, run_dirs, setup_run

from segctl.runs import RunLock


# root (as in CI) writes into read-only folders through these capabilities: a command run without them
# meets the folder's permissions as any user does
WITHOUT_ROOT_OVERRIDES = ["setpriv", "--inh-caps=-dac_override,-dac_read_search",
                          "--bounding-set=-dac_override,-dac_read_search", "--"]


def cli(runs: Path, *args: object, limit_file_size: int | None = None,
        extra_env: dict[str, str] | None = None, obey_permissions: bool = False) -> subprocess.CompletedProcess:
    env = {**os.environ, "SEGCTL_RUNS_DIR": str(runs), "COLUMNS": "200", **(extra_env or {})}
    prefix = WITHOUT_ROOT_OVERRIDES if obey_permissions and os.geteuid() == 0 else []

    def limit() -> None:  # a full disk, as root can still write to read-only folders
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_file_size, limit_file_size))

    return subprocess.run([*prefix, sys.executable, "-m", "segctl.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=REPO, timeout=300, preexec_fn=limit if limit_file_size else None)


REAL_CLI_EVERY = 8


def write_h5(path: Path, **datasets: np.ndarray) -> str:
    with h5py.File(path, "w") as handle:
        for name, values in datasets.items():
            handle.create_dataset(name, data=values)
    return str(path)


HELD_LOCKS: list[RunLock] = []
LATE = "29991231T235959"  # damaged runs are the newest: `latest` must skip them


def copy_run(source: Path, target: Path, **info_changes: object) -> Path:
    """A copy of a run under another id (its run.json says so), with `info_changes` applied."""
    shutil.copytree(source, target)
    info = json.loads((target / "run.json").read_text())
    info.update(id=target.name, **info_changes)
    (target / "run.json").write_text(json.dumps(info))
    (target / "lock").write_bytes(b"")
    return target


def plant_damaged_runs(runs: Path, learner: Path, encoder: Path, collect: Path) -> dict[str, str]:
    """One damaged run per kind of damage, each the newest of its command."""
    made: dict[str, str] = {}

    def damaged(name: str, source: Path, suffix: str) -> Path:
        path = copy_run(source, runs / source.parent.name / f"{LATE}.{len(made):03d}-{suffix}")
        made[name] = path.name
        return path

    path = damaged("info_dir", learner, "d00001")
    (path / "run.json").unlink()
    (path / "run.json").mkdir()
    path = damaged("info_type", learner, "d00002")
    (path / "run.json").write_text(json.dumps({**json.loads((learner / "run.json").read_text()), "status": 3}))
    path = damaged("info_pid", learner, "d00003")
    (path / "run.json").write_text(json.dumps({**json.loads((learner / "run.json").read_text()), "pid": "many"}))
    path = damaged("info_list", learner, "d00004")
    (path / "run.json").write_text("[1, 2, 3]")
    path = damaged("config_missing", learner, "d00005")
    (path / "config.json").unlink()
    path = damaged("config_corrupt", learner, "d00006")
    (path / "config.json").write_bytes(b"\x00\xff{{{ not json")
    path = damaged("config_list", learner, "d00007")
    (path / "config.json").write_text("[]")
    path = damaged("config_invalid", learner, "d00008")
    (path / "config.json").write_text(json.dumps({"trials": "many"}))
    path = damaged("summary_corrupt", learner, "d00009")
    (path / "summary.json").write_text("{\"first_balanced_trial\": ")
    path = damaged("summary_missing", learner, "d00010")
    (path / "summary.json").unlink()
    path = damaged("policy_truncated", learner, "d00011")
    (path / "policy.npz").write_bytes((learner / "policy.npz").read_bytes()[:300])
    path = damaged("policy_counts", learner, "d00012")
    arrays = dict(np.load(learner / "policy.npz"))
    np.savez(path / "policy.npz", **{**arrays, "counts": np.array([2**62, 2**62])})
    path = damaged("policy_nan", learner, "d00013")
    np.savez(path / "policy.npz", **{**arrays, "actor": np.full_like(arrays["actor"], np.nan)})
    path = damaged("checkpoint_truncated", learner, "d00014")
    (path / "checkpoint.npz").write_bytes((learner / "checkpoint.npz").read_bytes()[:100])
    set_status(path, "interrupted")
    path = damaged("checkpoint_missing", learner, "d00015")
    (path / "checkpoint.npz").unlink()
    set_status(path, "failed")
    path = damaged("checkpoint_shape", learner, "d00016")
    checkpoint = dict(np.load(learner / "checkpoint.npz"))
    np.savez(path / "checkpoint.npz", **{**checkpoint, "actor": np.zeros(7)})
    set_status(path, "interrupted")
    path = damaged("metrics_garbage", learner, "d00017")
    (path / "metrics.jsonl").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00garbage\xff\xfe\n")
    set_status(path, "interrupted")
    path = damaged("dead_bad_checkpoint", learner, "d00018")
    (path / "checkpoint.npz").write_bytes(b"PK\x03\x04 not a zip")
    set_status(path, "running", pid=2**22 + 12345)  # its process is gone
    path = damaged("model_json_layers", encoder, "d00019")
    description = json.loads((encoder / "model.json").read_text())
    (path / "model.json").write_text(json.dumps({**description, "layers": [4, 10**12, 3]}))
    path = damaged("model_json_corrupt", encoder, "d00020")
    (path / "model.json").write_text("{\"layers\": [4,")
    path = damaged("model_json_list", encoder, "d00021")
    (path / "model.json").write_text("[4, 64, 3]")
    path = damaged("model_shapes", encoder, "d00022")
    (path / "model.json").write_text(json.dumps({**description, "layers": [4, 65, 3]}))
    path = damaged("model_activation", encoder, "d00023")
    (path / "model.json").write_text(json.dumps({**description, "activation": "x" * 10_000}))
    path = damaged("model_code_ranges", encoder, "d00026")
    (path / "model.json").write_text(json.dumps({**description, "code_ranges": [{"p01": "low", "p99": "high"}] * 3}))
    path = damaged("model_code_ranges_order", encoder, "d00027")
    (path / "model.json").write_text(json.dumps({**description, "code_ranges": [{"p01": 1.0, "p99": -1.0}] * 3}))
    path = damaged("collect_info", collect, "d00024")
    (path / "run.json").write_text("{\"format\": 1, \"status\": \"completed\"")
    path = damaged("inputs_gone", encoder, "d00025")
    set_status(path, "interrupted")
    (path / "inputs.json").write_text("nonsense")
    return made


def set_status(path: Path, status: str, **changes: object) -> None:
    info = json.loads((path / "run.json").read_text())
    info.update(status=status, **changes)
    (path / "run.json").write_text(json.dumps(info))


def plant_bad_data(data: Path) -> None:
    """HDF5 files that are wrong in each way a reader can meet."""
    t = np.arange(10) * 0.001
    write_h5(data / "complex.h5", time=t, state=np.zeros((10, 4)) + 1j)
    with h5py.File(data / "compound.h5", "w") as handle:
        handle["time"] = t
        handle["state"] = np.zeros(10, dtype=[("a", "f8"), ("b", "f8")])
    with h5py.File(data / "group.h5", "w") as handle:
        handle["time"] = t
        handle.create_group("state")
    with h5py.File(data / "strings.h5", "w") as handle:
        handle["time"] = t
        handle["state"] = np.array([[b"a"] * 4] * 10)
    with h5py.File(data / "huge.h5", "w") as handle:  # declares 3.2 TB, stores almost nothing
        handle["time"] = t
        handle.create_dataset("state", shape=(10**11, 4), dtype="f8", chunks=(1024, 4))
    write_h5(data / "enormous.h5", time=t, state=np.full((10, 4), 1e300))
    write_h5(data / "nan_time.h5", time=np.full(10, np.nan), state=np.zeros((10, 4)))
    write_h5(data / "short_estimate.h5", time=t, state=np.zeros((10, 4)), state_estimate=np.zeros((3, 4)))
    write_h5(data / "flat.h5", time=t, state=np.zeros(10))
    write_h5(data / "scalar.h5", time=t, state=np.float64(3.0))
    (data / "folder.h5").mkdir()


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("catalogue")
    runs = root / "runs"
    for args in (["collect", "--set", "duration=2"],
                 ["collect", "--set", "duration=2"],
                 ["train-ac", "--set", "trials=2"],
                 ["train-sae", "--data", "latest", "--config", CONFIGS / "sae.toml", "--set", "finetune.iterations=1",
                  "--set", "pretrain.iterations=[1,1,1]"]):
        setup_run(runs, *args)
    collect_a, collect_b = (p.name for p in run_dirs(runs, "collect"))
    learner = run_dirs(runs, "train-ac")[0]
    encoder = run_dirs(runs, "train-sae")[0]
    # a train-sae run with a corrupt model.pt, and a train-ac run whose policy.npz holds pickles
    corrupt = runs / "train-sae" / (encoder.name[:-6] + "c0c0c0")
    shutil.copytree(encoder, corrupt)
    (corrupt / "model.pt").write_bytes(b"PK\x03\x04 broken zip")
    info = json.loads((corrupt / "run.json").read_text())
    info["id"] = corrupt.name
    (corrupt / "run.json").write_text(json.dumps(info))
    pickled = runs / "train-ac" / (learner.name[:-6] + "bad0bad"[:6])
    shutil.copytree(learner, pickled)
    np.savez(pickled / "policy.npz", actor=np.array([{"evil": 1}], dtype=object))
    live = copy_run(learner, runs / "train-ac" / (learner.name[:-6] + "a11ve0"), status="running", pid=os.getpid())
    live_encoder = copy_run(encoder, runs / "train-sae" / (encoder.name[:-6] + "a11ve1"), status="running",
                            pid=os.getpid())
    for run in (live, live_encoder):  # held by this test process, as a live run's lock is held by its process
        HELD_LOCKS.append(RunLock(run).acquire(run.name))
        HELD_LOCKS[-1].announce()
    damaged = plant_damaged_runs(runs, learner, encoder, run_dirs(runs, "collect")[0])
    data = root / "data"
    data.mkdir()
    t = np.arange(10) * 0.001
    bad_state = np.zeros((10, 4))
    bad_state[2, 1] = np.nan
    truncated = Path(write_h5(data / "truncated.h5", time=t, state=np.zeros((10, 4))))
    truncated.write_bytes(truncated.read_bytes()[:200])
    (data / "text.h5").write_text("plain text")
    (data / "empty.h5").write_bytes(b"")
    (data / "bad.toml").write_text("[controller\n")
    (data / "unknown.toml").write_text("speed = 3\n")
    (data / "a-file").write_text("not a folder")
    (data / "binary.toml").write_bytes(bytes(range(256)))
    (data / "deep.toml").write_text("initial_state = " + "[" * 200 + "]" * 200 + "\n")
    (data / "big.toml").write_text("x = \"" + "y" * 2_000_000 + "\"\n")
    (data / "folder.toml").mkdir()
    plant_bad_data(data)
    return {
        "runs": str(runs), "collect": collect_a, "collect_b": collect_b, "learner": learner.name,
        "encoder": encoder.name, "corrupt_model": corrupt.name, "pickled_policy": pickled.name,
        "running": live.name, "live_encoder": live_encoder.name, **damaged,
        "long_path": "/tmp/" + "x" * 5000 + ".toml",
        "missing": str(data / "missing.h5"), "truncated": str(truncated), "text": str(data / "text.h5"),
        "empty": str(data / "empty.h5"),
        "nostate": write_h5(data / "nostate.h5", time=t),
        "columns": write_h5(data / "columns.h5", time=t, state=np.zeros((10, 5))),
        "nan": write_h5(data / "nan.h5", time=t, state=bad_state),
        "inf": write_h5(data / "inf.h5", time=t, state=np.full((10, 4), -np.inf)),
        "short": write_h5(data / "short.h5", time=t[:1], state=np.zeros((1, 4))),
        "bad_toml": str(data / "bad.toml"), "unknown_toml": str(data / "unknown.toml"),
        "a_file": str(data / "a-file"), "data": str(data),
        "binary_toml": str(data / "binary.toml"), "deep_toml": str(data / "deep.toml"),
        "big_toml": str(data / "big.toml"), "folder_toml": str(data / "folder.toml"),
    }


SAE_FAST = ["--config", CONFIGS / "sae.toml", "--set", "finetune.iterations=1", "--set", "pretrain.iterations=[1,1,1]"]

# (arguments with {placeholders}, exit code, what stderr must say)
CATALOGUE: list[tuple[list[str], int, str]] = [
    # collect: config
    (["collect", "--set", "bogus=1"], 2, "bogus: unknown key"),
    (["collect", "--set", "duration=\"long\""], 2, "duration"),
    (["collect", "--set", "duration=0"], 2, "duration"),
    (["collect", "--set", "duration=-5"], 2, "duration"),
    (["collect", "--set", "sample_time=2", "--set", "duration=1"], 2, "must be smaller than duration"),
    (["collect", "--set", "episodes=0"], 2, "episodes"),
    (["collect", "--set", "segway.wheel_mass=-1"], 2, "segway.wheel_mass"),
    (["collect", "--set", "segway.gravity=nan"], 2, "segway.gravity"),
    (["collect", "--set", "initial_state=[0, 0]"], 2, "initial_state"),
    (["collect", "--set", "reference.kind=\"zigzag\""], 2, "reference"),
    (["collect", "--set", "controller.state_weights=[1, 1, 1]"], 2, "controller.state_weights"),
    (["collect", "--set", "=3"], 2, "key=value"),
    (["collect", "--config", "{missing}"], 2, "config file not found"),
    (["collect", "--config", "{bad_toml}"], 2, "not valid TOML"),
    (["collect", "--config", "{unknown_toml}"], 2, "speed: unknown key"),
    (["--runs-dir", "{a_file}", "collect", "--set", "duration=1"], 2, "cannot create the runs directory"),
    # train-ac
    (["train-ac", "--set", "features.counts=[30, 30, 30]"], 2, "ranges has 2 entries but counts has 3"),
    (["train-ac", "--set", "features.counts=[0, 30]"], 2, "features.counts.0"),
    (["train-ac", "--set", "features.counts=[30, 30, 30]", "--set", "features.ranges=[[-3, 3], [-25, 25], [-25, 25]]",
      "--set", "features.widths=[0.035, 2.5, 2.5]"], 2, "features.counts has 3 entries, but the learner observes 2"),
    (["train-ac", "--set", "input_memory=[0.9]"], 2, "observes 3 variables: ['alpha', 'alpha_dot'] and 1 input memory"),
    (["train-ac", "--set", "input_memory=[1.5]"], 2, "input_memory.0: Input should be less than 1"),
    (["train-ac", "--set", "features.widths=[-1, 2.5]"], 2, "features.widths"),
    (["train-ac", "--set", "observed=[\"theta\", \"alpha_dot\"]"], 2, "do not exist"),
    (["train-ac", "--set", "observed=[\"alpha\", \"alpha\"]"], 2, "repeat"),
    (["train-ac", "--set", "trials=0"], 2, "trials"),
    (["train-ac", "--set", "learning.trace_decay=1.0"], 2, "learning.trace_decay"),
    (["train-ac", "--set", "learning.trace_tolerance=0"], 2, "learning.trace_tolerance"),
    (["train-ac", "--set", "trial.sample_time=9"], 2, "must be smaller than duration"),
    (["train-ac", "--set", "features.ranges=\"auto\""], 2, "needs --encoder"),
    (["train-ac", "--resume", "{collect}"], 2, "expected train-ac"),
    (["train-ac", "--resume", "no-such-run"], 2, "no run matches"),
    (["train-ac", "--resume", "2"], 2, "ambiguous"),
    (["train-ac", "--resume", "{running}"], 2, "is being changed by pid"),
    (["train-ac", "--resume", "{learner}", "--set", "learning.actor_rate=0.1"], 2, "config differs"),
    (["train-ac", "--encoder", "{collect}", "--config", CONFIGS / "drl.toml"], 2, "expected train-sae"),
    (["train-ac", "--encoder", "{corrupt_model}", "--config", CONFIGS / "drl.toml"], 2, "corrupt or not a plain state_dict"),
    (["train-ac", "--encoder", "{encoder}", "--config", CONFIGS / "ac-link.toml"], 2, "3-D code but features.counts has 2"),
    (["train-ac", "--encoder", "{encoder}", "--config", CONFIGS / "drl.toml", "--set", "input_memory=[0.9]",
      "--set", "features.counts=[12, 12, 12, 5]"], 2, "input_memory on a code (train-ac --encoder) is not supported"),
    # train-sae
    (["train-sae", *SAE_FAST], 2, "needs --data"),
    (["train-sae", "--data", "{missing}", *SAE_FAST], 2, "data file not found"),
    (["train-sae", "--data", "{text}", *SAE_FAST], 2, "not a readable HDF5"),
    (["train-sae", "--data", "{empty}", *SAE_FAST], 2, "not a readable HDF5"),
    (["train-sae", "--data", "{truncated}", *SAE_FAST], 2, "not a readable HDF5"),
    (["train-sae", "--data", "{nostate}", *SAE_FAST], 2, "no 'state' dataset"),
    (["train-sae", "--data", "{columns}", *SAE_FAST], 2, "must have 4 columns"),
    (["train-sae", "--data", "{nan}", *SAE_FAST], 2, "non-finite"),
    (["train-sae", "--data", "{inf}", *SAE_FAST], 2, "non-finite"),
    (["train-sae", "--data", "{short}", *SAE_FAST], 2, "at least 2 are needed"),
    (["train-sae", "--data", "{learner}", *SAE_FAST], 2, "is a train-ac run; expected collect"),
    (["train-sae", "--data", "{collect}", *SAE_FAST, "--set", "layers=[4, 8, 5]"], 2, "larger than the input"),
    (["train-sae", "--data", "{collect}", *SAE_FAST, "--set", "layers=[2, 8, 1]"], 2, "must start with the state dimension"),
    (["train-sae", "--data", "{collect}", *SAE_FAST, "--set", "activation=\"swish\""], 2, "activation"),
    (["train-sae", "--data", "{collect}", "--validation", "{nan}", *SAE_FAST], 2, "non-finite"),
    # evaluate
    (["evaluate", "{collect}"], 2, "expected train-ac or train-sae"),
    (["evaluate", "{pickled_policy}"], 2, "refused to unpickle"),
    (["evaluate", "{encoder}"], 2, "needs --data"),
    (["evaluate", "{encoder}", "--data", "{columns}"], 2, "must have 4 columns"),
    (["evaluate", "{corrupt_model}", "--data", "{collect}"], 2, "corrupt or not a plain state_dict"),
    (["evaluate", "{learner}", "--set", "random_starts=-1"], 2, "random_starts"),
    # the realistic plant (issue 38) and its evaluation
    (["evaluate", "{learner}", "--horizon", "-1"], 2, "horizon"),
    (["evaluate", "{learner}", "--plant-draws", "0"], 2, "plant_draws"),
    (["evaluate", "{learner}", "--set", "plant.noise_std=[0.1]"], 2, "plant.noise_std"),
    (["evaluate", "{learner}", "--plant", "/nonexistent/plant.toml"], 2, "plant.toml"),
    (["train-ac", "--set", "plant.parameter_spread=1.5"], 2, "plant.parameter_spread"),
    (["train-ac", "--set", 'plant.spread_parameters=["colour"]'], 2, "unknown parameters"),
    (["train-ac", "--set", 'plant.rates=["sensor", "tachometer"]'], 2, "plant.rates"),
    (["train-ac", "--resume", "{learner}", "--plant", "configs/plant-realistic.toml"], 2, "a resumed run keeps its own plant"),
    (["collect", "--set", "plant.encoder_counts=[-1, 0]"], 2, "plant.encoder_counts"),
    (["evaluate", "{learner}", "--set", "max_start_angle=4"], 2, "max_start_angle"),
    (["evaluate", "{running}"], 2, "not completed"),
    # learning through a delayed plant (issue 39)
    (["train-ac", "--set", "learning.actor_lag=9"], 2, "learning.actor_lag"),
    (["train-ac", "--set", "learning.actor_lag=-1"], 2, "learning.actor_lag"),
    (["train-ac", "--set", "learning.actor_lag=0.5"], 2, "learning.actor_lag"),
    (["train-ac", "--config", "configs/mlac-link.toml", "--set", "learning.actor_lag=1"], 2,
     "learning.actor_lag is for the exploration actor"),
    (["train-ac", "--config", "configs/mbac-link-wheel.toml", "--set", "learning.actor_lag=1", "--set",
      'learner.imagined_actor="lookahead"'], 2, "the lookahead actor of imagined trials"),
    (["train-ac", "--config", "configs/mbac-link-wheel.toml", "--set", "learner.model_delay=-1"], 2, "learner.model_delay"),
    (["train-ac", "--config", "configs/mbac-link-wheel.toml", "--set", "learner.model_delay=true"], 2, "learner.model_delay"),
    # report and runs
    (["report", "no-such-run"], 2, "no-such-run"),
    (["report", "{collect}", "zzzz"], 2, "zzzz"),
    (["runs", "show", "nope"], 2, "no run matches 'nope'"),
    (["collect", "--sett", "x=1"], 2, "No such option"),
]


TRAIN_AC = ["train-ac", "--set", "trials=2"]
SAE_DATA = ["train-sae", "--data", "{collect}", *SAE_FAST]
FOUR_DIMS = ["--set", "observed=[\"alpha\", \"beta\", \"alpha_dot\", \"beta_dot\"]",
             "--set", "reward.state_weights=[1, 0, 0.1, 0.1]",
             "--set", "features.ranges=[[-3, 3], [-3, 3], [-9, 9], [-9, 9]]", "--set", "features.widths=[1, 1, 1, 1]"]

# The second pass (issue 11), by class of fault. (arguments, exit code, what stderr must say[, environment])
NON_FINITE: list[tuple] = [
    (["collect", "--set", "duration=inf"], 2, "duration: Input should be a finite number"),
    (["collect", "--set", "duration=nan"], 2, "duration: Input should be a finite number"),
    (["collect", "--set", "sample_time=inf"], 2, "sample_time: Input should be a finite number"),
    (["collect", "--set", "initial_state=[nan, 0, 0, 0]"], 2, "initial_state.0: Input should be a finite number"),
    (["collect", "--set", "initial_state_spread=[inf, 0, 0, 0]"], 2, "initial_state_spread.0"),
    (["collect", "--set", "controller.input_weight=inf"], 2, "controller.input_weight"),
    (["collect", "--set", "controller.excitation_std=nan"], 2, "controller.excitation_std"),
    (["collect", "--set", "reference.levels=[0, inf]"], 2, "reference.steps.levels.1"),
    (["collect", "--set", "segway.link_mass=inf"], 2, "segway.link_mass"),
    (["collect", "--set", "max_substep=nan"], 2, "max_substep"),
    (["collect", "--set", "initial_state=[1e300, 0, 0, 0]"], 2, "1e+300 is beyond 1e+09"),
    (["collect", "--set", "segway.gravity=1e300"], 2, "segway.gravity: 1e+300 is beyond"),
    ([*TRAIN_AC, "--set", "learning.exploration_variance=inf"], 2, "learning.exploration_variance"),
    ([*TRAIN_AC, "--set", "learning.critic_rate=inf"], 2, "learning.critic_rate"),
    ([*TRAIN_AC, "--set", "learning.actor_rate=nan"], 2, "learning.actor_rate"),
    ([*TRAIN_AC, "--set", "learning.critic_rate=1e300"], 2, "learning.critic_rate: 1e+300 is beyond"),
    ([*TRAIN_AC, "--set", "trial.start_state=[nan, 0, 0, 0]"], 2, "trial.start_state.0"),
    ([*TRAIN_AC, "--set", "features.ranges=[[-inf, 3], [-25, 25]]"], 2, "features.ranges"),
    ([*TRAIN_AC, "--set", "features.widths=[inf, 2.5]"], 2, "features.widths"),
    ([*TRAIN_AC, "--set", "reward.input_weight=inf"], 2, "reward.input_weight"),
    ([*TRAIN_AC, "--set", "reward.state_weights=[nan, 0.3]"], 2, "reward.state_weights"),
    ([*TRAIN_AC, "--set", "balance.threshold=inf"], 2, "balance.threshold"),
    ([*TRAIN_AC, "--set", "trial.duration=inf"], 2, "trial.duration"),
    ([*TRAIN_AC, "--set", "learning.discount=nan"], 2, "learning.discount"),
    ([*SAE_DATA, "--set", "finetune.learning_rate=inf"], 2, "finetune.learning_rate"),
    ([*SAE_DATA, "--set", "weight_decay=nan"], 2, "weight_decay"),
    ([*SAE_DATA, "--set", "input_noise=inf"], 2, "input_noise"),
    ([*SAE_DATA, "--set", "variable_weights=[1, 1, 1e200, 1]"], 2, "variable_weights"),
    (["evaluate", "{learner}", "--set", "max_start_angle=nan"], 2, "max_start_angle"),
    (["evaluate", "{learner}", "--set", "lqr_beta_weight=inf"], 2, "lqr_beta_weight"),
]
TOO_LARGE: list[tuple] = [
    ([*TRAIN_AC, "--set", "learning.trace_tolerance=1e-300", "--set", "learning.trace_decay=0.99999999",
      "--set", "learning.discount=0.99999999"], 2, "x 25 active features"),
    ([*SAE_DATA, "--set", "device=\"cuda\""], 2, "device = 'cuda' but no CUDA device is available"),
    ([*TRAIN_AC, "--set", "features.counts=[1000000000, 30]"], 2, "features.counts.0: Input should be less than or equal to 100000"),
    ([*TRAIN_AC, "--set", "features.counts=[100000, 100000]"], 2, "make 1e+10 features"),
    ([*TRAIN_AC, *FOUR_DIMS, "--set", "features.counts=[100000, 100000, 100000, 100000]"], 2, "make 1e+20 features"),
    ([*TRAIN_AC, *FOUR_DIMS, "--set", "features.counts=[65536, 65536, 65536, 65536]"], 2, "features; at most"),
    ([*TRAIN_AC, "--set", "trial.duration=1e9"], 2, "trial.duration: Input should be less than or equal to 100000"),
    ([*TRAIN_AC, "--set", "trial.sample_time=1e-300"], 2, "trial.sample_time: Input should be greater than or equal to"),
    ([*TRAIN_AC, "--set", "trial.duration=100000", "--set", "trial.sample_time=0.01"], 2, "at most 1e+06 fit a trial"),
    ([*TRAIN_AC, "--set", "max_substep=1e-300"], 2, "max_substep"),
    ([*TRAIN_AC, "--set", "trial.sample_time=10", "--set", "trial.duration=100", "--set", "max_substep=1e-6"], 2,
     "sub-steps per sample"),
    ([*TRAIN_AC, "--set", "trials=1000000000"], 2, "trials: Input should be less than or equal to 10000000"),
    ([*TRAIN_AC, "--set", "eval_every=100000000"], 2, "eval_every"),
    ([*TRAIN_AC, "--set", "observed=[\"alpha\", \"alpha\", \"alpha\", \"alpha\", \"alpha\"]"], 2, "observed"),
    (["--memory-budget", "0.001", *TRAIN_AC, "--set", "features.counts=[1000, 1000]"], 2,
     "features.counts: the run would need about"),
    ([*TRAIN_AC, "--set", "features.counts=[3000, 3000]"], 2, "features.counts: the run would need about",
     {"SEGCTL_MEMORY_BUDGET": "0.05"}),
    ([*TRAIN_AC, "--set", "features.active=1000"], 2, "features.active"),
    (["collect", "--set", "episodes=1000000000"], 2, "episodes: Input should be less than or equal to 100000"),
    (["collect", "--set", "duration=1e9"], 2, "duration: Input should be less than or equal to 100000"),
    (["collect", "--set", "sample_time=1e-300"], 2, "sample_time: Input should be greater than or equal to"),
    (["collect", "--set", "duration=100000", "--set", "sample_time=0.000001"], 2, "samples; at most"),
    (["collect", "--set", "max_substep=1e-300"], 2, "max_substep"),
    (["collect", "--set", "controller.excitation_hold=100000000000"], 2, "controller.excitation_hold"),
    (["collect", "--set", "reference.levels=[" + ", ".join(["1"] * 10_001) + "]"], 2, "reference.steps.levels"),
    (["--memory-budget", "0.01", "collect", "--set", "duration=10000", "--set", "episodes=10"], 2,
     "duration / sample_time x episodes: the run would need about"),
    (["collect", "--set", "seed=-1"], 2, "seed: Input should be greater than or equal to 0"),
    (["collect", "--seed", str(2**70)], 2, "seed: Input should be less than or equal to 4294967295"),
    (["collect", "--seed", "abc"], 2, "Invalid value"),
    ([*TRAIN_AC, "--seed", "-5"], 2, "seed: Input should be greater than or equal to 0"),
    ([*TRAIN_AC, "--set", "seed=4294967296"], 2, "seed: Input should be less than or equal to 4294967295"),
    ([*SAE_DATA, "--set", "layers=[4, 100000000, 3]"], 2, "layers.1: Input should be less than or equal to 1000000"),
    ([*SAE_DATA, "--set", "layers=[4, " + ", ".join(["8"] * 40) + ", 3]", "--set", "pretrain.iterations=[1]"], 2, "layers"),
    (["--memory-budget", "0.01", *SAE_DATA, "--set", "layers=[4, 1000000, 3]", "--set", "pretrain.iterations=[1, 1]"], 2,
     "chunk_size / batch_size: the run would need about"),
    ([*SAE_DATA, "--set", "finetune.iterations=100000000000"], 2, "finetune.iterations"),
    ([*SAE_DATA, "--set", "pretrain.iterations=[1000000000000, 1]"], 2, "pretrain.iterations.0"),
    ([*SAE_DATA, "--set", "batch_size=0"], 2, "batch_size"),
    ([*SAE_DATA, "--set", "max_samples=1"], 2, "max_samples"),
    ([*SAE_DATA, "--seed", "-1"], 2, "seed"),
    (["evaluate", "{learner}", "--set", "random_starts=1000000000"], 2, "random_starts"),
    (["evaluate", "{learner}", "--seed", str(2**64)], 2, "seed"),
    (["evaluate", "{encoder}", "--data", "{collect}", "--set", "probe_degree=50"], 2, "probe_degree"),
    (["--memory-budget", "-1", "collect"], 2, "the memory budget must be a positive number"),
    (["collect"], 2, "SEGCTL_MEMORY_BUDGET must be a number", {"SEGCTL_MEMORY_BUDGET": "lots"}),
]
DAMAGED_STORE: list[tuple] = [
    (["evaluate", "{info_dir}"], 2, "is a directory, not a file"),
    (["evaluate", "{info_type}"], 2, "is damaged: 'status' is int"),
    (["evaluate", "{info_pid}"], 2, "is damaged: 'pid' is str"),
    (["evaluate", "{info_list}"], 2, "its top level is list, not dict"),
    (["evaluate", "{config_missing}"], 2, "config.json is missing"),
    (["evaluate", "{config_corrupt}"], 2, "config.json is corrupt (not JSON"),
    (["evaluate", "{config_list}"], 2, "its top level is list"),
    (["evaluate", "{config_invalid}"], 2, "trials: Input should be a valid integer"),
    (["evaluate", "{summary_corrupt}"], 2, "summary.json is corrupt"),
    (["evaluate", "{summary_missing}"], 2, "completed but summary.json is missing"),
    (["evaluate", "{policy_truncated}"], 2, "is corrupt or truncated"),
    (["evaluate", "{policy_counts}"], 2, "are not a grid segctl makes"),
    (["evaluate", "{policy_nan}"], 2, "the weights hold non-finite values"),
    (["report", "{config_corrupt}"], 2, "is damaged: config.json"),
    (["report", "{collect}", "{info_type}"], 2, "is damaged"),
    (["train-sae", "--data", "{collect_info}", *SAE_FAST], 2, "is corrupt (not JSON"),
    (["train-ac", "--encoder", "{model_json_layers}", "--config", CONFIGS / "drl.toml"], 2, "are not 2 to 32 sizes"),
    (["train-ac", "--encoder", "{model_json_corrupt}", "--config", CONFIGS / "drl.toml"], 2, "model.json is corrupt"),
    (["train-ac", "--encoder", "{model_json_list}", "--config", CONFIGS / "drl.toml"], 2, "top level is list"),
    (["train-ac", "--encoder", "{model_shapes}", "--config", CONFIGS / "drl.toml"], 2, "does not match the architecture"),
    (["train-ac", "--encoder", "{model_activation}", "--config", CONFIGS / "drl.toml"], 2, "unknown activation"),
    (["train-ac", "--encoder", "{model_code_ranges}", "--config", CONFIGS / "drl.toml"], 2,
     "model.json's code_ranges are not pairs of numbers (p01, p99)"),
    (["train-ac", "--encoder", "{model_code_ranges_order}", "--config", CONFIGS / "drl.toml"], 2,
     "model.json's code_ranges must be 3 finite ranges, low < high"),
    (["evaluate", "{model_json_layers}", "--data", "{collect}"], 2, "are not 2 to 32 sizes"),
    (["evaluate", "{model_shapes}", "--data", "{collect}"], 2, "does not match the architecture"),
    (["runs", "show", "{info_dir}"], 2, "is a directory, not a file"),
]
RESUMES: list[tuple] = [
    (["train-ac", "--resume", "{learner}"], 2, "is completed: nothing to resume; --set trials=N with N > 2 extends it"),
    (["train-ac", "--resume", "{learner}", "--set", "trials=1"], 2, "trials = 1 is fewer than the 2 it has done"),
    (["train-ac", "--resume", "{learner}", "--seed", "7"], 2, "config differs"),
    (["train-ac", "--resume", "{learner}", "--encoder", "{encoder}"], 2, "drop --encoder"),
    (["train-ac", "--resume", "{checkpoint_truncated}"], 2, "checkpoint"),
    (["train-ac", "--resume", "{checkpoint_missing}"], 2, "no checkpoint in"),
    (["train-ac", "--resume", "{checkpoint_shape}"], 2, "does not match the run (900 features"),
    (["train-ac", "--resume", "{metrics_garbage}"], 2, "metrics.jsonl holds 0 readable records but the checkpoint is at trial 2"),
    (["train-ac", "--resume", "{dead_bad_checkpoint}"], 2, "is corrupt or truncated"),
    (["train-ac", "--resume", "{config_corrupt}"], 2, "config.json is corrupt"),
    (["train-sae", "--resume", "{encoder}"], 2, "is completed: nothing to resume"),
    (["train-sae", "--resume", "{live_encoder}"], 2, "is being changed by pid"),
    (["train-sae", "--resume", "{encoder}", "--data", "{collect}"], 2, "drop the other options"),
    (["train-sae", "--resume", "{inputs_gone}"], 2, "inputs.json of run"),
    (["train-sae", "--resume", "{learner}"], 2, "expected train-sae"),
]
DATA_FILES: list[tuple] = [
    ([*SAE_FAST[:0], "train-sae", "--data", "{data}/complex.h5", *SAE_FAST], 2, "'state' holds complex values"),
    (["train-sae", "--data", "{data}/compound.h5", *SAE_FAST], 2, "'state' holds compound or opaque values"),
    (["train-sae", "--data", "{data}/group.h5", *SAE_FAST], 2, "'state' is a group, not a dataset"),
    (["train-sae", "--data", "{data}/strings.h5", *SAE_FAST], 2, "'state' holds text values"),
    (["train-sae", "--data", "{data}/huge.h5", *SAE_FAST], 2, "'state' declares 3.2e+03 GB"),
    (["train-sae", "--data", "{data}/enormous.h5", *SAE_FAST], 2, "'state' holds values up to 1e+300"),
    (["train-sae", "--data", "{data}/nan_time.h5", *SAE_FAST], 2, "'time' holds non-finite values"),
    (["train-sae", "--data", "{data}/short_estimate.h5", *SAE_FAST], 2, "'state_estimate' has shape (3, 4); 'state' has 10 rows"),
    (["train-sae", "--data", "{data}/flat.h5", *SAE_FAST], 2, "must have 4 columns"),
    (["train-sae", "--data", "{data}/scalar.h5", *SAE_FAST], 2, "must have 4 columns"),
    (["train-sae", "--data", "{data}/folder.h5", *SAE_FAST], 2, "data file is not a file"),
    (["train-sae", "--data", "{collect}", "--validation", "{data}/complex.h5", *SAE_FAST], 2, "complex values"),
    (["evaluate", "{encoder}", "--data", "{data}/huge.h5"], 2, "declares"),
    (["evaluate", "{encoder}", "--data", "{data}/enormous.h5"], 2, "holds values up to"),
    (["evaluate", "{learner}", "--data", "{collect}"], 2, "--data is for evaluating a train-sae run"),
]
PARSING: list[tuple] = [
    ([*TRAIN_AC, "--set", "learning.critic_rate=true"], 2, "learning.critic_rate: Input should be a valid number (got True)"),
    ([*TRAIN_AC, "--set", "trials=true"], 2, "trials: Input should be a valid integer (got True)"),
    ([*TRAIN_AC, "--set", "trial.random_first_input=1"], 2, "trial.random_first_input: Input should be a valid boolean"),
    ([*TRAIN_AC, "--set", "trials=2.5"], 2, "trials: Input should be a valid integer"),
    (["collect", "--set", "episodes=false"], 2, "episodes: Input should be a valid integer"),
    (["collect", "--set", "duration=1\nepisodes = 5"], 2, "--set 'duration': the value must be on one line"),
    (["collect", "--set", "duration=1\rx=2"], 2, "must be on one line"),
    (["collect", "--set", "initial_state=" + "[" * 100 + "]" * 100], 2, "nests more than 8 levels deep"),
    (["collect", "--set", "initial_state=" + "[" * 5000 + "]" * 5000], 2, "nests more than 8 levels deep"),
    (["collect", "--set", "reference.kind=\"" + "z" * 100_000 + "\""], 2, "characters)"),
    (["collect", "--set", "a..b=1"], 2, "--set expects key=value"),
    (["collect", "--set", ". =1"], 2, "--set expects key=value"),
    (["collect", "--set", "duration.x=1"], 2, "duration: Input should be a valid number"),
    (["collect", "--set", "duration=1", "--set", "duration.x=1"], 2, "'duration' is a value, not a table"),
    (["collect", "--config", "{long_path}"], 2, "File name too long"),
    (["collect", "--config", "{folder_toml}"], 2, "config file is not a file"),
    (["collect", "--config", "{binary_toml}"], 2, "not valid TOML: not UTF-8"),
    (["collect", "--config", "{deep_toml}"], 2, "nests more than 8 levels deep"),
    (["collect", "--config", "{big_toml}"], 2, "larger than 1000000 bytes"),
    (["train-sae", "--data", "/tmp/" + "d" * 5000 + ".h5", *SAE_FAST], 2, "File name too long"),
    (["evaluate", "/tmp/" + "r" * 5000], 2, "no run matches"),
    (["train-ac", "--resume", "r" * 5000], 2, "no run matches"),
    (["runs", "list", "--command", "bogus"], 2, "--command 'bogus' is not a segctl command"),
    (["runs", "list", "--limit", "-1"], 2, "--limit must be 0 (all) or a positive number"),
    (["runs", "list", "--limit", "many"], 2, "Invalid value"),
    (["--runs-dir", "{long_path}", "collect", "--set", "duration=1"], 2, "File name too long"),
]
SECOND_PASS = NON_FINITE + TOO_LARGE + DAMAGED_STORE + RESUMES + DATA_FILES + PARSING


def snapshot(root: Path) -> dict[str, tuple[int, str]]:
    """Every file and folder under `root` (hidden ones too) with its size and content hash."""
    found: dict[str, tuple[int, str]] = {}
    for path in sorted(root.rglob("*")):
        relative = str(path.relative_to(root))
        if path.is_dir():
            found[relative] = (-1, "")
        else:
            data = path.read_bytes()
            found[relative] = (len(data), hashlib.sha1(data).hexdigest())
    return found


def fill(arguments: list[object], store: dict[str, str]) -> list[str]:
    return [str(a).format(**store) if isinstance(a, str) else str(a) for a in arguments]


def statuses(runs: Path) -> dict[str, str]:
    found = {}
    for run_json in runs.glob("*/*/run.json"):
        if run_json.is_file():
            found[run_json.parent.name] = json.loads(run_json.read_text())["status"]
    return found


@pytest.mark.parametrize(("index", "entry"), list(enumerate(CATALOGUE + SECOND_PASS)), ids=lambda v: None)
def test_bad_input(store: dict[str, str], index: int, entry: tuple) -> None:
    arguments, code, message, *rest = entry
    runs = Path(store["runs"])
    before = snapshot(runs.parent)
    run = in_process if code == 2 and index % REAL_CLI_EVERY else cli
    result = run(runs, *fill(arguments, store), extra_env=rest[0] if rest else None)
    assert result.returncode == code, result.stderr[-3000:]
    assert message.format(**store) in result.stderr, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert len(result.stderr) < 5000  # one message, never an echo of megabytes of input
    assert snapshot(runs.parent) == before  # nothing written, no run changed (not even a lock file)
def test_full_disk_fails_cleanly(store: dict[str, str], tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    result = cli(runs, "collect", "--set", "duration=1", limit_file_size=512)
    assert result.returncode == 1 and "cannot write a run" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert not run_dirs(runs, "collect")  # nothing half-made is left


def test_full_disk_during_a_run_marks_it_failed(store: dict[str, str], tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    result = cli(runs, "collect", "--set", "duration=2", limit_file_size=20_000)  # data.h5 does not fit
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    (run,) = run_dirs(runs, "collect")
    assert json.loads((run / "run.json").read_text())["status"] == "failed"


def test_read_only_runs_directory(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "collect").mkdir(parents=True)
    os.chmod(runs / "collect", 0o555)
    try:
        result = cli(runs, "collect", "--set", "duration=1", obey_permissions=True)
        assert_input_error(result, "cannot create a run")
    finally:
        os.chmod(runs / "collect", 0o755)
