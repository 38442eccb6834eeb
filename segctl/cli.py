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
) -> None:
    """Learn to balance with the actor-critic of Algorithm 1 on normalised RBFs."""

    def body() -> None:
        from segctl.commands.train_ac import run_train_ac
        from segctl.config import TrainAcConfig, load_config
        from segctl.errors import InputError
        from segctl.runner import execute
        from segctl.runs import resolve_run

        root = _root()
        if resume is None:
            validated = load_config(TrainAcConfig, config, set_, seed)
            run, summary = execute("train-ac", validated, run_train_ac, root)
        else:
            previous = resolve_run(root, resume, "train-ac")
            from segctl.runs import is_stale

            info = previous.info()
            if info.get("status") == "running" and not is_stale(info):
                raise InputError(f"run {previous.id} is still running (pid {info.get('pid')}); stop it before resuming")
            stored = TrainAcConfig.model_validate(previous.config())
            if config is not None or set_ or seed is not None:
                requested = load_config(TrainAcConfig, config, set_, seed)
                if requested != stored:
                    raise InputError(f"--resume {previous.id}: the config differs from the run's; resume takes the run's own config")
            run, summary = execute(
                "train-ac", stored, lambda c, r: run_train_ac(c, r, resume=True), root, run=previous
            )
        _print_summary(run, summary)

    _guarded(body)


@app.command()
def evaluate(
    reference: RunReference,
    config: ConfigOption = None,
    set_: SetOption = None,
    seed: SeedOption = None,
) -> None:
    """Greedy rollouts of a train-ac policy against the saturated discrete LQR."""

    def body() -> None:
        from segctl.commands.evaluate import run_evaluate_policy
        from segctl.config import EvaluateConfig, load_config
        from segctl.runner import execute
        from segctl.runs import resolve_run

        root = _root()
        validated = load_config(EvaluateConfig, config, set_, seed)
        target = resolve_run(root, reference, "train-ac")
        if target.info().get("status") != "completed":
            from segctl.errors import InputError

            raise InputError(f"run {target.id} is {target.info().get('status')}, not completed: nothing to evaluate")
        run, summary = execute(
            "evaluate", validated, lambda c, r: run_evaluate_policy(c, r, target), root,
            parents=[target.id],
        )
        _print_summary(run, summary)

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
