"""The `segctl` command line: one thin function per subcommand, no science here.

Each command calls `segctl.commands.<command>.prepare(context, ...) -> Plan` (config,
inputs and memory checked, nothing written) and `segctl.runner.execute(plan, context)`
(claim or lock the run, run it, record how it ended); this module only parses options
and prints. Heavy modules (numpy, numba, h5py, torch, matplotlib) are imported inside the
commands, so `segctl --help` starts fast.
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
PlantOption = Annotated[
    Optional[Path], typer.Option("--plant", help="A plant file (configs/plant-realistic.toml): its plant table; --set plant.key=... after it.")
]


def _with_plant(plant: Path | None, overrides: list[str] | None) -> list[str]:
    """--plant's settings, then the user's --set overrides (which win)."""
    from segctl.config import plant_file_overrides

    return plant_file_overrides(plant) + list(overrides or [])

_state: dict[str, Any] = {"runs_dir": None, "memory_budget": None}


@app.callback()
def _main(
    runs_dir: Annotated[
        Optional[Path], typer.Option("--runs-dir", help="Run store root (default: $SEGCTL_RUNS_DIR or ./runs).")
    ] = None,
    memory_budget: Annotated[
        Optional[float], typer.Option("--memory-budget", help="GB one run may use (default: $SEGCTL_MEMORY_BUDGET or half the machine).")
    ] = None,
) -> None:
    _state["runs_dir"] = runs_dir
    _state["memory_budget"] = memory_budget


def _context() -> Any:
    from segctl.memory import memory_budget
    from segctl.runner import Context
    from segctl.runs import runs_root

    return Context(runs_root(_state["runs_dir"]), memory_budget(_state["memory_budget"]))


def _root() -> Path:
    from segctl.runs import runs_root

    return runs_root(_state["runs_dir"])


def _fail(error: SegctlError) -> None:
    typer.echo(f"error: {error}", err=True)
    raise typer.Exit(error.exit_code)


def _guarded(body: Callable[[], None]) -> None:
    """Run a command body; every error becomes a one-line message and its exit code, never a traceback.

    SegctlError carries its own code. Anything else escaped the checks: an OSError is about
    a path the user gave (exit 2); the rest is a segctl bug, shown in one line (exit 1)
    with the traceback behind SEGCTL_DEBUG=1.
    """
    try:
        body()
    except SegctlError as error:
        _fail(error)
    except OSError as error:
        from segctl.errors import InputError
        from segctl.files import describe_os_error

        _fail(InputError(f"cannot use {str(error.filename)[:200] if error.filename else 'a path'}: {describe_os_error(error)}"))
    except (KeyboardInterrupt, typer.Exit):
        raise
    except Exception as error:
        import os

        if os.environ.get("SEGCTL_DEBUG"):
            raise
        _fail(SegctlError(f"unexpected {type(error).__name__}: {str(error)[:300]} (SEGCTL_DEBUG=1 shows the traceback)"))


def _launch(prepare: Callable[..., Any], *args: Any, **options: Any) -> tuple[Any, dict[str, Any]]:
    """prepare(context, ...) -> Plan, then execute it: the one path of every command."""
    from segctl.runner import execute

    context = _context()
    plan = prepare(context, *args, **options)
    return execute(plan, context)


def _print_summary(run: Any, summary: dict[str, Any], prefix: str = "") -> None:
    from rich.console import Console

    console = Console()
    console.print(f"{prefix}[bold green]completed[/] {run.command} run [bold]{run.id}[/]  ({run.path})")
    flat = {k: v for k, v in summary.items() if not isinstance(v, (dict, list))}
    for key, value in flat.items():
        console.print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
    for table in _per_variable_tables(summary):
        console.print(table)


# An auto-encoder's reconstruction per variable beside PCA-3's: (title, the code's key, PCA-3's key).
PER_VARIABLE = (("training data", "per_variable", "pca3_train_per_variable"),
                ("validation data", "validation_per_variable", "pca3_validation_per_variable"),
                ("data", "per_variable", "pca3_per_variable"))


def _per_variable_tables(summary: dict[str, Any]) -> list[Any]:
    """Rich tables of R^2 and rms per variable, the code's beside PCA-3's, for each pair the summary holds."""
    from rich.table import Table

    tables = []
    for title, code_key, pca_key in PER_VARIABLE:
        code, pca = summary.get(code_key), summary.get(pca_key)
        if not isinstance(code, dict) or not isinstance(pca, dict):
            continue
        table = Table(title=f"reconstruction of the {title}, per variable", title_justify="left")
        for column in ("variable", "R^2 code", "R^2 PCA-3", "rms code", "rms PCA-3"):
            table.add_column(column, justify="left" if column == "variable" else "right")
        for variable, figures in code.items():
            other = pca.get(variable, {})
            table.add_row(variable, *(f"{value:.4g}" if isinstance(value, (int, float)) else "-" for value in (
                figures.get("r2"), other.get("r2"), figures.get("rms"), other.get("rms"))))
        tables.append(table)
    return tables


@app.command()
def collect(config: ConfigOption = None, set_: SetOption = None, seed: SeedOption = None,
            plant: PlantOption = None) -> None:
    """Run the observer-based feedback controller and write data.h5 (Section 4.1.2)."""

    def body() -> None:
        from segctl.commands import collect

        _print_summary(*_launch(collect.prepare, config, _with_plant(plant, set_), seed))

    _guarded(body)


RunReference = Annotated[str, typer.Argument(help="Run path, id, unique id prefix, or 'latest'.")]


@app.command("train-ac")
def train_ac(
    config: ConfigOption = None,
    set_option: SetOption = None,
    seed: SeedOption = None,
    resume: Annotated[Optional[str], typer.Option("--resume", help="Continue this train-ac run from its checkpoint (--set trials=N extends a completed one).")] = None,
    encoder: Annotated[
        Optional[str], typer.Option("--encoder", help="Observe through this train-sae run's encoder (Algorithm 3).")
    ] = None,
    seeds: Annotated[
        Optional[str], typer.Option("--seeds", help="Several seeds at once, each its own run: 0-9, 1,4,7 or a mix.")
    ] = None,
    jobs: Annotated[Optional[int], typer.Option("--jobs", help="Processes for --seeds (default: every core).")] = None,
    plant: PlantOption = None,
) -> None:
    """Learn to balance with the actor-critic of Algorithm 1 (Algorithm 3 with --encoder)."""

    def body() -> None:
        from segctl.commands import train_ac
        from segctl.errors import InputError

        if plant is not None and resume is not None:
            raise InputError("--plant is for a new run: a resumed run keeps its own plant")
        set_ = _with_plant(plant, set_option)
        if seeds is None:
            if jobs is not None:
                raise InputError("--jobs goes with --seeds")
            _print_summary(*_launch(train_ac.prepare, config, set_, seed, resume=resume, encoder=encoder))
            return
        if seed is not None or resume is not None:
            raise InputError("--seeds runs new runs: drop --seed and --resume")
        _train_seeds(config, set_, seeds, encoder, jobs)

    _guarded(body)


def _train_seeds(config: Path | None, overrides: list[str] | None, seeds: str, encoder: str | None,
                 jobs: int | None) -> None:
    """Each seed prepared once and run through the runner (in workers); each completed run printed as
    a single-seed command prints it; a failed seed fails the command."""
    from rich.console import Console

    from segctl.commands.train_ac_seeds import SeedResult, parse_seeds, prepare_seeds, run_seeds
    from segctl.errors import RunFailed
    from segctl.progress import progress_bar

    chosen = parse_seeds(seeds)
    context = _context()
    plans, workers = prepare_seeds(context, config, overrides, chosen, encoder, jobs)
    with progress_bar("train-ac seeds", len(chosen)) as advance:
        def done(result: SeedResult) -> None:
            summary = result.summary
            advance(status=f"seed {result.seed}: "
                    + (f"first balanced {summary['first_balanced_trial']}" if summary else "failed"))

        results = run_seeds(context, chosen, plans, workers, done)
    for result in results:
        if result.run is not None and result.summary is not None:
            _print_summary(result.run, result.summary, f"seed {result.seed}: ")
        else:
            Console(stderr=True).print(f"seed {result.seed}: [red]{result.error}[/]")
    failed = [result for result in results if result.error]
    if failed:
        raise RunFailed(f"{len(failed)} of {len(results)} seeds failed (seed {failed[0].seed}: {failed[0].error})")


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
        from segctl.commands import train_sae

        _print_summary(*_launch(train_sae.prepare, data, validation, config, set_, seed, resume=resume))

    _guarded(body)


@app.command()
def evaluate(
    reference: RunReference,
    data: DataOption = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    seed: SeedOption = None,
    horizon: Annotated[Optional[float], typer.Option("--horizon", help="Seconds per rollout (60: a minute); the trial's figure is reported too.")] = None,
    plant: PlantOption = None,
    plant_draws: Annotated[Optional[int], typer.Option("--plant-draws", help="Plants drawn from --plant per start.")] = None,
) -> None:
    """Evaluate a train-ac policy (rollouts against the LQR) or a train-sae model (--data)."""

    def body() -> None:
        from segctl.commands import evaluate

        options = [f"horizon={horizon!r}"] if horizon is not None else []
        options += [f"plant_draws={plant_draws}"] if plant_draws is not None else []
        overrides = _with_plant(plant, options + list(set_ or []))
        _print_summary(*_launch(evaluate.prepare, reference, data, config, overrides, seed))

    _guarded(body)


@app.command()
def report(references: Annotated[list[str], typer.Argument(help="Runs to report on (path, id, prefix, 'latest').")]) -> None:
    """One HTML page with the thesis's figures for the given runs, side by side."""

    def body() -> None:
        from segctl.commands import report

        _run, summary = _launch(report.prepare, references)
        typer.echo(summary["page"])

    _guarded(body)


@app.command()
def sweep(
    config: ConfigOption = None,
    set_: SetOption = None,
    seed: SeedOption = None,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes on this machine.")] = 1,
    storage: Annotated[Optional[str], typer.Option("--storage", help="Optuna RDB storage URL (postgresql://...) instead of the run's journal file.")] = None,
    join: Annotated[Optional[str], typer.Option("--join", help="Add this machine's workers to a study in --storage.")] = None,
    resume: Annotated[Optional[str], typer.Option("--resume", help="Continue this killed sweep run.")] = None,
) -> None:
    """Multi-objective search over a train-ac preset (Optuna), tuning seeds apart from hold-out seeds."""

    def body() -> None:
        from segctl.commands import sweep

        _print_summary(*_launch(sweep.prepare, config, set_, seed, workers=workers, storage=storage, join=join,
                                resume=resume))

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
    from segctl import cpu_profile

    problem = cpu_profile.profile_problem(cpu_profile.chosen_profile())
    if problem:  # before any command: its numbers would not be the profile's
        typer.echo(f"error: {problem}", err=True)
        sys.exit(2)
    try:
        app()
    except SegctlError as error:  # raised outside a command body
        typer.echo(f"error: {error}", err=True)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
