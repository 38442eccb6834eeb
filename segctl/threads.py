"""How many threads torch and the BLAS libraries use, so that parallel processes share the cores.

Processes that segctl starts itself (sweep workers, `train-ac --seeds --jobs N`) each get
cores // N threads instead of every core: N processes of all the cores would spin on cores that
are busy. The thread count is read from the environment when a library loads, so it is set in
the environment for spawned processes, and in torch directly where torch is already loaded.
MKL's and OpenMP's dynamic choice of threads is switched off: it can change the summation order under
load. MKL runs in its conditional-numerical-reproducibility mode (MKL_CBWR=AUTO: the same code path
whatever the alignment of the arrays): without it the float32 auto-encoder's reconstruction once
differed between two processes with the same weights and data on a busy machine.
OpenMP threads wait passively (sleep rather than spin between parallel regions): spinning threads
beside busy processes made train-sae several times slower (docs/speed.md has the figures). Set
OMP_WAIT_POLICY=ACTIVE for the last few per cent on a machine that does nothing else.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
FIXED = {"MKL_DYNAMIC": "FALSE", "OMP_DYNAMIC": "FALSE", "MKL_CBWR": "AUTO", "OMP_WAIT_POLICY": "PASSIVE"}


def cores_per_process(processes: int) -> int:
    """The cores shared among `processes` (each at least one)."""
    return max(1, (os.cpu_count() or 1) // max(processes, 1))


def fix_library_threads() -> None:
    """Settings every segctl process starts with (before torch or numpy load): no dynamic threads."""
    for name, value in FIXED.items():
        os.environ.setdefault(name, value)


def limit_threads(threads: int) -> None:
    """This process (and what it starts) uses `threads` threads from now on."""
    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


@contextmanager
def limited_threads(threads: int) -> Iterator[None]:
    """The environment of processes started inside the block says `threads` threads."""
    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    for name in THREAD_VARIABLES:
        os.environ[name] = str(threads)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """BLAS and LAPACK on one thread inside the block: their sums are then the same whatever the
    machine's thread settings, so a result (a least-squares fit) depends only on its inputs. With
    OpenBLAS's threads the last bits of a solve change with the thread count, and a learner that
    feeds on the fit diverges from there."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
