"""Errors a user can act on, with the exit code the CLI gives for each.

Exit 2: the input is wrong (usage, config, data file, run reference); exit 1: the run
itself failed (numerical fault, disk error). Both print one message, never a traceback.
"""

from __future__ import annotations


class SegctlError(Exception):
    """A failure with a message meant for the user."""

    exit_code = 1


class InputError(SegctlError):
    """Bad input: config, overrides, data files, run references. Exit code 2."""

    exit_code = 2


class RunInterrupted(SegctlError):
    """The run was stopped by Ctrl-C or SIGTERM and ended `interrupted`. Exit code 1. `reason`, where
    known, is how it ended ("interrupted by SIGTERM"), what a run around it records as its own end."""

    exit_code = 1

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason

    def __reduce__(self) -> tuple[type, tuple[str, str | None]]:  # pickled whole, from a worker process
        return type(self), (str(self), self.reason)


class RunFailed(SegctlError):
    """The computation failed (e.g. non-finite weights). Exit code 1."""

    exit_code = 1


class StoreError(SegctlError):
    """The run store could not be written (a full disk, a read-only folder). Exit code 1.

    Not the computation's fault: a sweep stops on it rather than count a configuration as failed.
    """

    exit_code = 1


def shorten(value: object, limit: int = 80, quote: bool = True) -> str:
    """repr(value) (or str with `quote=False`), cut to `limit` characters: a message never echoes megabytes."""
    text = repr(value) if quote else str(value)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"
