"""How many threads torch and the BLAS libraries use, so that parallel processes share the cores.

Processes that segctl starts itself (sweep workers, `train-ac --seeds --jobs N`) each get
cores // N threads instead of every core: N processes of all the cores would spin on cores that
are busy. The thread count is read from the environment when a library loads, so it is set in
the environment for spawned processes, and in torch directly where torch is already loaded.
MKL's and OpenMP's dynamic choice of threads is switched off: it can change the summation order under
load. MKL runs in its conditional-numerical-reproducibility mode (MKL_CBWR=AUTO: the same code path
whatever the alignment of the arrays): without it the float32 auto-encoder's reconstruction once
differed in the fifth digit between two processes with the same weights and data (a busy CI machine;
the asinh inverse amplifies float32's last bits), and on this machine AUTO gives the same weights
as before, bit for bit (sae-wide.toml, 20 fine-tuning iterations).
OpenMP threads wait passively (sleep rather than spin between parallel regions): measured on 2
cores, `train-sae --config configs/sae-wide.toml` took 12.1 s alone and 47.5 s beside two busy
processes with spinning threads, 14.8 s and 27.0 s with passive ones. Set OMP_WAIT_POLICY=ACTIVE
for the last 20 % on a machine that does nothing else.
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
