"""`segctl --help` stays light: no torch, no matplotlib, no numba, no optuna at start-up."""

from __future__ import annotations

import subprocess
import sys


def test_help_imports_no_heavy_modules() -> None:
    code = (
        "import sys\n"
        "from segctl.cli import app\n"
        "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('torch', 'matplotlib', 'numba', 'h5py', 'scipy', 'gymnasium', 'optuna', 'sqlalchemy') if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "collect" in result.stdout
    assert result.stdout.strip().splitlines()[-1] == "[]"
