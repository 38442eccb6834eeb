"""`segctl runs list | show`: browse the run store."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from segctl.errors import InputError
from segctl.runs import (
    COMMANDS,
    Run,
    display_status,
    iter_run_dirs,
    load_run_info,
    resolve_run,
    run_problem,
)

HEADLINE_METRIC = {
    "collect": "tracking_rms",
    "train-ac": "first_balanced_trial",
    "train-sae": "validation_mse",
    "evaluate": "success_rate",
    "report": "figures",
    "sweep": "configurations",
}
_STATUS_STYLE = {"completed": "green", "running": "cyan", "failed": "red", "interrupted": "yellow", "stale": "magenta",
                 "broken": "bold red"}


def _age(started: str | None) -> str:
    if not started:
        return "?"
    try:
        then = dt.datetime.fromisoformat(started.replace("Z", "+00:00"))
    except ValueError:
        return "?"
    seconds = (dt.datetime.now(dt.UTC) - then).total_seconds()
    for unit, size in (("d", 86400), ("h", 3600), ("m", 60)):
        if seconds >= size:
            return f"{seconds / size:.0f}{unit}"
    return f"{seconds:.0f}s"


def _headline(run: Run) -> str:
    key = HEADLINE_METRIC.get(run.command)
    summary = run.summary()  # an unreadable one raises InputError: the run is listed as broken
    if key is None or summary is None:
        return ""
    value = summary.get(key)
    shown = f"{value:.4g}" if isinstance(value, float) else str(value)[:40]
    return f"{key}={shown}"


RICH_TABLE_ROWS = 200
"""Beyond this many rows the listing is plain aligned text: a rich table of thousands of rows takes seconds."""


def _row(path: Path) -> tuple[str, str, str, str, str]:
    """One listing row; a damaged run is `broken`, with the reason where the headline would be."""
    problem = run_problem(path)
    if problem:
        return path.name, path.parent.name, "broken", "", problem
    info = load_run_info(path)
    return path.name, path.parent.name, display_status(info, path), _age(info.get("started")), _headline(Run(path))


def list_runs(root: Path, command: str | None, limit: int) -> None:
    if command is not None and command not in COMMANDS:
        raise InputError(f"--command {command[:40]!r} is not a segctl command; choose from {', '.join(COMMANDS)}")
    if limit < 0:
        raise InputError(f"--limit must be 0 (all) or a positive number, got {limit}")
    paths = iter_run_dirs(root, command)
    if limit > 0:
        paths = paths[-limit:]
    rows = [_row(path) for path in reversed(paths)]
    columns = ("id", "command", "status", "age", "headline")
    if len(rows) > RICH_TABLE_ROWS:
        widths = [max(len(column), *(len(row[i]) for row in rows)) for i, column in enumerate(columns)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
        lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in rows]
        print(f"runs in {root} ({len(rows)})\n" + "\n".join(lines))
        return
    table = Table(title=f"runs in {root}")
    for column in columns:
        table.add_column(column)
    for name, kind, status, age, headline in rows:
        style = _STATUS_STYLE.get(status, "white")
        table.add_row(name, kind, f"[{style}]{status}[/]", age, headline)
    Console().print(table)


def _lineage(root: Path, run: Run, depth: int = 0, seen: frozenset[str] = frozenset()) -> list[str]:
    lines = [f"{'  ' * depth}{run.command}/{run.id}"]
    if run.id in seen or depth > 20:  # a damaged run.json could make a cycle
        return [lines[0] + " (cycle)"]
    for parent in run.info().get("parents", []):
        try:
            lines += _lineage(root, resolve_run(root, parent), depth + 1, seen | {run.id})
        except InputError:
            lines.append(f"{'  ' * (depth + 1)}{parent[:60]} (missing or damaged)")
    return lines


def _print_json_file(console: Console, title: str, read: Any) -> None:
    console.print(f"[bold]{title}[/]")
    try:
        data = read()
    except InputError as error:
        console.print(f"  [bold red]broken:[/] {error}")
        return
    if data is None:
        console.print("  (none yet)")
    else:
        console.print_json(json.dumps(data))


def show_run(root: Path, reference: str) -> None:
    run = resolve_run(root, reference)
    info = run.info()
    console = Console()
    status = display_status(info, run.path)
    console.print(f"[bold]{run.command}[/] run [bold]{run.id}[/]  status: [{_STATUS_STYLE.get(status, 'white')}]{status}[/]")
    console.print(f"  path: {run.path}\n  started: {info.get('started')}  finished: {info.get('finished')}")
    console.print(f"  segctl {info.get('segctl_version')}  git {info.get('git_commit')} dirty={info.get('git_dirty')}  seed={info.get('seed')}")
    if info.get("error"):
        console.print(f"  [red]error:[/] {info['error']}")
    console.print("[bold]lineage[/]")
    for line in _lineage(root, run):
        console.print("  " + line)
    _print_json_file(console, "config", run.config)
    _print_json_file(console, "summary", run.summary)
