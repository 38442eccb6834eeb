"""Where numba keeps segctl's compiled kernels: one folder per version of the code they are built from.

numba's on-disk cache (`cache=True`, segctl/compiled.py) is invalidated when a function's own source
file changes, not when a function it calls or a constant it reads changes in another file (numba's
documented limitation): after an edit, or a `git pull`, of rl/kernel/updates.py alone, run_trial would
load from the cache as compiled against the old updates, and a run would compute with yesterday's
equations without a word. So before numba loads, segctl points NUMBA_CACHE_DIR at a folder named by a
hash of every source its kernels can reach (segway/, rl/, sae/ and compiled.py): a change there
compiles afresh, a change elsewhere (the command line, the run store, the report) does not. The folder
is named by the CPU profile too (segctl/cpu_profile.py): numba keeps every CPU's entries for a function in
one index file, which two processes compiling for two profiles at once (CI's set-up) would each rewrite,
one losing the other's kernels. A NUMBA_CACHE_DIR set by the user wins; where no cache folder can be
made, numba's default stays.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

KERNEL_SOURCES = ("segway", "rl", "sae", "compiled.py")
"""What compiled code can reach, relative to the package: the science packages and the decorator."""
KEPT_VERSIONS = 8
"""Kernel folders kept (the newest by use; a version of the code has one per CPU profile used): older
code's kernels go (numba tolerates a cache that disappears under a running process: it compiles again)."""


def sources_digest(package: Path) -> str:
    """A hash of the names and contents of every .py file under KERNEL_SOURCES, in a fixed order."""
    digest = hashlib.sha256()
    for name in KERNEL_SOURCES:
        root = package / name
        files = [root] if root.is_file() else sorted(root.rglob("*.py"))
        for path in files:
            digest.update(path.relative_to(package).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:16]


def cache_root() -> Path:
    """$XDG_CACHE_HOME/segctl/kernels, or ~/.cache/segctl/kernels."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "segctl" / "kernels"


def version_folder(profile: str) -> Path | None:
    """This code's kernel folder for the CPU profile, made and marked as the newest in use, the oldest
    beyond KEPT_VERSIONS removed; None where it cannot be made (a read-only home)."""
    folder = cache_root() / f"{sources_digest(Path(__file__).resolve().parent)}-{profile}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)
    except OSError:
        return None
    _prune(folder.parent)
    return folder


def apply(profile: str) -> str | None:
    """Point numba at this code's kernel folder for the CPU profile (unless the user set NUMBA_CACHE_DIR);
    the folder, or None."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    folder = version_folder(profile)
    if folder is None:  # numba's own default (beside the sources) stays
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:  # loaded before segctl: make it read the setting again
        from numba.core import config

        config.reload_config()
    return str(folder)


def _prune(root: Path) -> None:
    """Remove all but the KEPT_VERSIONS most recently used kernel folders."""
    import shutil

    try:
        folders = sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in folders[KEPT_VERSIONS:]:
        shutil.rmtree(old, ignore_errors=True)
