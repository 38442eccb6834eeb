"""A worker process stops when its parent is gone: its run ends `interrupted`, never orphaned.

The parent of segctl's worker processes (`train-ac --seeds`, a sweep) can die with no chance to stop
them: SIGKILL, the OOM killer, a machine's supervisor. A worker left on its own would go on writing
into the store for as long as its run takes (and a pool's worker would then wait for work for ever).
So each worker polls its parent's pid; once it has been re-parented, it interrupts itself as Ctrl-C
would (its run ends `interrupted`, resumable) and gives its work a grace period to end.
"""

from __future__ import annotations

import os
import signal
import threading
import time

POLL_SECONDS = 0.5
GRACE_SECONDS = 30.0


def interrupt_if_orphaned(parent: int, done: threading.Event, grace: float = GRACE_SECONDS) -> bool:
    """If this process's parent is no longer `parent`: SIGINT itself and wait up to `grace` for `done`
    (its work has ended), exiting at once if it has not; then True. False while the parent lives."""
    if os.getppid() == parent:
        return False
    os.kill(os.getpid(), signal.SIGINT)
    if not done.wait(grace):
        os._exit(1)
    return True


def watch_pool_worker(idle: threading.Event, poll_seconds: float = POLL_SECONDS) -> threading.Thread:
    """A daemon thread that ends this pool worker once its parent is gone: its run interrupted, then the
    process (nothing else would end it: the pool's queue never closes); `idle` is set while no run is
    in progress."""
    parent = os.getppid()

    def watch() -> None:
        while not interrupt_if_orphaned(parent, idle):
            time.sleep(poll_seconds)
        os._exit(1)

    thread = threading.Thread(target=watch, daemon=True, name="segctl-parent-watch")
    thread.start()
    return thread
