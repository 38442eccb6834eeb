"""A rich progress bar for long work, on stderr so stdout stays for results."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

_ENABLED = [True]


def show_progress(enabled: bool) -> None:
    """Turn the bars of this process on or off (a sweep's workers run hundreds of quiet runs)."""
    _ENABLED[0] = enabled


@contextmanager
def progress_bar(description: str, total: int) -> Iterator[Callable[..., None]]:
    """Yields `advance(status="...")`: one step forward, with a short status text."""
    if not _ENABLED[0]:
        yield lambda status="", steps=1: None
        return
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[status]}"),
    )
    with Progress(*columns, console=Console(stderr=True), transient=False) as progress:
        task = progress.add_task(description, total=total, status="")

        def advance(status: str = "", steps: int = 1) -> None:
            progress.update(task, advance=steps, status=status)

        yield advance


@contextmanager
def working(description: str) -> Iterator[None]:
    """A spinner with `description` on stderr while the block runs (work with no steps to count)."""
    if not _ENABLED[0]:
        yield
        return
    with Console(stderr=True).status(description):
        yield
