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
    Run,
    display_status,
    iter_run_dirs,
    load_run_info,
    read_json,
    resolve_run,
)

HEADLINE_METRIC = {
    "collect": "tracking_rms",
    "train-ac": "first_balanced_trial",
    "train-sae": "validation_mse",
    "evaluate": "success_rate",
    "report": "figures",
}
_STATUS_STYLE = {"completed": "green", "running": "cyan", "failed": "red", "interrupted": "yellow", "stale": "magenta"}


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


def _headline(path: Path, command: str) -> str:
    key = HEADLINE_METRIC.get(command)
    summary_file = path / "summary.json"
    if key is None or not summary_file.exists():
        return ""
    try:
        value = read_json(summary_file).get(key)
    except (json.JSONDecodeError, OSError, AttributeError):
        return "(unreadable summary)"
    shown = f"{value:.4g}" if isinstance(value, float) else str(value)
    return f"{key}={shown}"


RICH_TABLE_ROWS = 200
"""Beyond this many rows the listing is plain aligned text: a rich table of thousands of rows takes seconds."""


def _row(path: Path) -> tuple[str, str, str, str, str]:
    try:
        info = load_run_info(path)
    except InputError as error:
        return path.name, path.parent.name, "unreadable", "", str(error)
    return path.name, path.parent.name, display_status(info), _age(info.get("started")), _headline(path, path.parent.name)


def list_runs(root: Path, command: str | None, limit: int) -> None:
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
        style = "red" if status == "unreadable" else _STATUS_STYLE.get(status, "white")
        table.add_row(name, kind, f"[{style}]{status}[/]", age, headline)
    Console().print(table)


def _lineage(root: Path, run: Run, depth: int = 0) -> list[str]:
    lines = [f"{'  ' * depth}{run.command}/{run.id}"]
    for parent in run.info().get("parents", []):
        try:
            lines += _lineage(root, resolve_run(root, parent), depth + 1)
        except InputError:
            lines.append(f"{'  ' * (depth + 1)}{parent} (missing)")
    return lines


def show_run(root: Path, reference: str) -> None:
    run = resolve_run(root, reference)
    info = run.info()
    console = Console()
    status = display_status(info)
    console.print(f"[bold]{run.command}[/] run [bold]{run.id}[/]  status: [{_STATUS_STYLE.get(status, 'white')}]{status}[/]")
    console.print(f"  path: {run.path}\n  started: {info.get('started')}  finished: {info.get('finished')}")
    console.print(f"  segctl {info.get('segctl_version')}  git {info.get('git_commit')} dirty={info.get('git_dirty')}  seed={info.get('seed')}")
    if info.get("error"):
        console.print(f"  [red]error:[/] {info['error']}")
    console.print("[bold]lineage[/]")
    for line in _lineage(root, run):
        console.print("  " + line)
    console.print("[bold]config[/]")
    console.print_json(json.dumps(run.config()))
    summary: Any = run.summary()
    console.print("[bold]summary[/]")
    if summary is None:
        console.print("  (none yet)")
    else:
        console.print_json(json.dumps(summary))
