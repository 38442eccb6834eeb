"""The `segctl` command line: one thin function per subcommand, no science here.

Each command: parse -> load TOML preset -> apply `--set key=value` -> validate (before
anything is written) -> claim a run directory -> `run_<command>(config, run)` -> summary.
Heavy modules (numpy, numba, h5py, torch, matplotlib) are imported inside the commands,
so `segctl --help` starts fast.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from segctl.errors import SegctlError

app = typer.Typer(
    name="segctl",
    help="Learn to balance a two-wheeled segway with actor-critic RL and stacked auto-encoders.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
runs_app = typer.Typer(help="Browse the run store.", no_args_is_help=True)
app.add_typer(runs_app, name="runs")

ConfigOption = Annotated[Optional[Path], typer.Option("--config", "-c", help="TOML preset (see configs/).")]
SetOption = Annotated[
    Optional[list[str]], typer.Option("--set", help="Override a config key: --set key.sub=value (repeatable).")
]
SeedOption = Annotated[Optional[int], typer.Option("--seed", help="Random seed (overrides the config's).")]

_state: dict[str, Any] = {"runs_dir": None}


@app.callback()
def _main(
    runs_dir: Annotated[
        Optional[Path], typer.Option("--runs-dir", help="Run store root (default: $SEGCTL_RUNS_DIR or ./runs).")
    ] = None,
) -> None:
    _state["runs_dir"] = runs_dir


def _root() -> Path:
    from segctl.runs import runs_root

    return runs_root(_state["runs_dir"])


def _fail(error: SegctlError) -> None:
    typer.echo(f"error: {error}", err=True)
    raise typer.Exit(error.exit_code)


def _guarded(body: Callable[[], None]) -> None:
    """Run a command body; a SegctlError becomes a one-line message and its exit code."""
    try:
        body()
    except SegctlError as error:
        _fail(error)


def _print_summary(run: Any, summary: dict[str, Any]) -> None:
    from rich.console import Console

    console = Console()
    console.print(f"[bold green]completed[/] {run.command} run [bold]{run.id}[/]  ({run.path})")
    flat = {k: v for k, v in summary.items() if not isinstance(v, (dict, list))}
    for key, value in flat.items():
        console.print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")


@app.command()
def collect(config: ConfigOption = None, set_: SetOption = None, seed: SeedOption = None) -> None:
    """Run the observer-based feedback controller and write data.h5 (Section 4.1.2)."""

    def body() -> None:
        from segctl.commands.collect import run_collect
        from segctl.config import CollectConfig, load_config
        from segctl.runner import execute

        validated = load_config(CollectConfig, config, set_, seed)
        run, summary = execute("collect", validated, run_collect, _root())
        _print_summary(run, summary)

    _guarded(body)


RunReference = Annotated[str, typer.Argument(help="Run path, id, unique id prefix, or 'latest'.")]


@app.command("train-ac")
def train_ac(
    config: ConfigOption = None,
    set_: SetOption = None,
    seed: SeedOption = None,
    resume: Annotated[Optional[str], typer.Option("--resume", help="Continue this train-ac run from its checkpoint.")] = None,
    encoder: Annotated[
        Optional[str], typer.Option("--encoder", help="Observe through this train-sae run's encoder (Algorithm 3).")
    ] = None,
) -> None:
    """Learn to balance with the actor-critic of Algorithm 1 (Algorithm 3 with --encoder)."""

    def body() -> None:
        from segctl.commands.train_ac import load_encoder, run_train_ac
        from segctl.config import TrainAcConfig, load_config
        from segctl.errors import InputError
        from segctl.runner import execute
        from segctl.runs import resolve_run

        root = _root()
        if resume is None:
            validated = load_config(TrainAcConfig, config, set_, seed)
            parents: list[str] = []
            function = run_train_ac
            if encoder is not None:
                model_run = resolve_run(root, encoder, "train-sae")
                _require_completed(model_run)
                arrays, ranges = load_encoder(model_run, validated)
                _check_grid(validated, ranges)
                parents = [model_run.id]
                function = lambda c, r: run_train_ac(c, r, encoder=arrays, code_ranges=ranges, encoder_run=model_run.id)  # noqa: E731
            elif validated.features.ranges == "auto" or validated.features.widths == "auto":
                raise InputError("features.ranges or widths = 'auto' needs --encoder <train-sae run>")
            run, summary = execute("train-ac", validated, function, root, parents=parents)
        else:
            previous = resolve_run(root, resume, "train-ac")
            _refuse_live(previous)
            info = previous.info()
            stored = TrainAcConfig.model_validate(previous.config())
            if config is not None or set_ or seed is not None:
                requested = load_config(TrainAcConfig, config, set_, seed)
                if requested != stored:
                    raise InputError(f"--resume {previous.id}: the config differs from the run's; resume takes the run's own config")
            parents = info.get("parents", [])
            if parents:
                model_run = resolve_run(root, parents[0], "train-sae")
                arrays, ranges = load_encoder(model_run, stored)
                function = lambda c, r: run_train_ac(c, r, resume=True, encoder=arrays, code_ranges=ranges, encoder_run=model_run.id)  # noqa: E731
            else:
                function = lambda c, r: run_train_ac(c, r, resume=True)  # noqa: E731
            run, summary = execute("train-ac", stored, function, root, run=previous)
        _print_summary(run, summary)

    _guarded(body)


def _check_grid(config: Any, ranges: Any) -> None:
    """Build the grid once before claiming a run, so layout errors exit 2 with nothing written."""
    from segctl.errors import InputError
    from segctl.rl.training import build_grid

    try:
        build_grid(config, ranges)
    except ValueError as error:
        raise InputError(str(error)) from None


DataOption = Annotated[Optional[str], typer.Option("--data", help="A collect run (or a data.h5 path).")]


@app.command("train-sae")
def train_sae(
    data: DataOption = None,
    validation: Annotated[Optional[str], typer.Option("--validation", help="A collect run to validate on.")] = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    seed: SeedOption = None,
    resume: Annotated[Optional[str], typer.Option("--resume", help="Continue this train-sae run from its checkpoint.")] = None,
) -> None:
    """Train the stacked auto-encoder of Algorithm 2 on collected data."""

    def body() -> None:
        from segctl.config import SaeConfig, load_config
        from segctl.data import training_states
        from segctl.errors import InputError
        from segctl.runner import execute
        from segctl.runs import resolve_run

        root = _root()
        previous = None
        if resume is not None:
            previous = resolve_run(root, resume, "train-sae")
            _refuse_live(previous)
            validated = SaeConfig.model_validate(previous.config())
            if config is not None or set_ or seed is not None or data or validation:
                raise InputError(f"--resume {previous.id} takes the run's own config and data; drop the other options")
            from segctl.commands.train_sae import recorded_inputs

            train_path, validation_path = recorded_inputs(previous)
            parents = previous.info().get("parents", [])
        else:
            if data is None:
                raise InputError("train-sae needs --data <collect run>")
            validated = load_config(SaeConfig, config, set_, seed)
            train_path, train_parent = _data_file(root, data)
            validation_path, validation_parent = _data_file(root, validation) if validation else (None, None)
            parents = [p for p in (train_parent, validation_parent) if p]
        train_states = training_states(train_path, validated.max_samples)
        validation_states = training_states(validation_path, validated.max_samples) if validation_path else None
        from segctl.commands.train_sae import (
            run_train_sae,  # torch: only once the inputs are known good
        )

        run, summary = execute(
            "train-sae", validated,
            lambda c, r: run_train_sae(c, r, train_states, validation_states, train_path, validation_path,
                                       resume=previous is not None),
            root, parents=parents, run=previous,
        )
        _print_summary(run, summary)

    _guarded(body)


def _refuse_live(run: Any) -> None:
    """A run still running in a live process cannot be resumed."""
    from segctl.errors import InputError
    from segctl.runs import is_stale

    info = run.info()
    if info.get("status") == "running" and not is_stale(info):
        raise InputError(f"run {run.id} is still running (pid {info.get('pid')}); stop it before resuming")


def _data_file(root: Path, reference: str) -> tuple[Path, str | None]:
    """A data.h5 from a collect run reference, or a direct path to an HDF5 file."""
    from segctl.runs import resolve_run

    candidate = Path(reference)
    if candidate.is_file() or candidate.suffix in (".h5", ".hdf5"):
        return candidate, None  # read_data reports a missing or bad file
    run = resolve_run(root, reference, "collect")
    _require_completed(run)
    return run.artifact("data.h5"), run.id


def _require_completed(run: Any) -> None:
    from segctl.errors import InputError

    status = run.info().get("status")
    if status != "completed":
        raise InputError(f"run {run.id} is {status}, not completed")


@app.command()
def evaluate(
    reference: RunReference,
    data: DataOption = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    seed: SeedOption = None,
) -> None:
    """Evaluate a train-ac policy (rollouts against the LQR) or a train-sae model (--data)."""

    def body() -> None:
        from segctl.config import EvaluateConfig, SaeEvaluateConfig, load_config
        from segctl.errors import InputError
        from segctl.runner import execute
        from segctl.runs import resolve_run

        root = _root()
        target = resolve_run(root, reference, ("train-ac", "train-sae") if reference != "latest" else "train-ac")
        _require_completed(target)
        # everything is loaded and checked before a run directory is claimed
        if target.command == "train-sae":
            from segctl.commands.evaluate_sae import load_inputs, run_evaluate_sae

            if data is None:
                raise InputError("evaluating a train-sae run needs --data <collect run>")
            validated = load_config(SaeEvaluateConfig, config, set_, seed)
            data_path, data_parent = _data_file(root, data)
            model, states, train_states = load_inputs(target, data_path)
            function = lambda c, r: run_evaluate_sae(c, r, model, states, train_states)  # noqa: E731
            parents = [target.id] + ([data_parent] if data_parent else [])
        else:
            from segctl.commands.evaluate import load_trained, run_evaluate_policy

            validated = load_config(EvaluateConfig, config, set_, seed)
            trained, policy = load_trained(target)
            function = lambda c, r: run_evaluate_policy(c, r, trained, policy)  # noqa: E731
            parents = [target.id]
        run, summary = execute("evaluate", validated, function, root, parents=parents)
        _print_summary(run, summary)

    _guarded(body)


@app.command()
def report(references: Annotated[list[str], typer.Argument(help="Runs to report on (path, id, prefix, 'latest').")]) -> None:
    """One HTML page with the thesis's figures for the given runs, side by side."""

    def body() -> None:
        from segctl.commands.report import run_report
        from segctl.config import ReportConfig
        from segctl.runner import execute
        from segctl.runs import resolve_run

        root = _root()
        runs = [resolve_run(root, reference, None if reference != "latest" else "train-ac") for reference in references]
        run, summary = execute("report", ReportConfig(runs=[r.id for r in runs]), lambda c, r: run_report(runs, r), root,
                               parents=[r.id for r in runs])
        typer.echo(summary["page"])

    _guarded(body)


@runs_app.command("list")
def runs_list(
    command: Annotated[Optional[str], typer.Option("--command", help="Only runs of this command.")] = None,
    limit: Annotated[int, typer.Option("--limit", help="Show the newest N runs (0: all).")] = 50,
) -> None:
    """A table of runs: id, command, status (stale if its process died), age, headline metric."""

    def body() -> None:
        from segctl.commands.browse import list_runs

        list_runs(_root(), command, limit)

    _guarded(body)


@runs_app.command("show")
def runs_show(reference: Annotated[str, typer.Argument(help="Run path, id, id prefix, or 'latest'.")]) -> None:
    """A run's status, config, summary and lineage."""

    def body() -> None:
        from segctl.commands.browse import show_run

        show_run(_root(), reference)

    _guarded(body)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except SegctlError as error:  # raised outside a command body
        typer.echo(f"error: {error}", err=True)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
