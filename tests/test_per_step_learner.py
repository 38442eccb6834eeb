"""A learner with a new per-step actor update, added the way docs/learners.md says: these edits to a copy
of segctl, and nothing else, make a learner that trains through the CLI.

The toy learner's actor takes the TD error's sign only (vartheta <- vartheta + alpha_a sign(delta) Delta u
phi(x)). Its update is compiled here by numba on its own; the copy's trial kernel runs interpreted
(NUMBA_DISABLE_JIT, the same Python numba compiles), because compiling the whole trial of a changed
kernel costs the better part of a minute, and the point is which files a learner touches.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import CONFIGS, REPO, run_dirs

SIGN_UPDATE = '''

@kernel
def actor_sign_update(actor: np.ndarray, indices: np.ndarray, values: np.ndarray, n: int, step: float) -> None:
    """vartheta = vartheta + alpha_a sign(delta) Delta u phi(x): Eq. 2.1.16 with the TD error's sign only
    (`step` is alpha_a sign(delta) Delta u)."""
    add_features(actor, indices, values, n, step)
'''
TOY_MODULE = '''"""'toy-sign': Algorithm 1 with an actor that takes only the TD error's sign."""

from segctl.rl.learners import Learner, register

LEARNER = register(Learner(name="toy-sign", description="a test's learner: sign-of-TD actor", colour="tab:olive",
                           online_actor="sign"))
'''
PATCH: dict[str, list[tuple[str, str]] | str] = {  # file -> (text, replacement) edits, or a new file's text
    "segctl/rl/kernel/records.py": [
        ('STEP_KINDS = ("exploration", "model", "lookahead")', 'STEP_KINDS = ("exploration", "model", "lookahead", "sign")'),
        ('"lookahead"))\n', '"lookahead"))\nSIGN_STEP = STEP_KINDS.index("sign")\n')],
    "segctl/rl/kernel/updates.py": [("\n\n@kernel\ndef critic_td0_update", SIGN_UPDATE + "\n\n@kernel\ndef critic_td0_update")],
    "segctl/rl/kernel/learning_step.py": [
        ("import MODEL_STEP, ", "import MODEL_STEP, SIGN_STEP, "),
        ("from segctl.rl.kernel.updates import Trace, actor_exploration_update",
         "from segctl.rl.kernel.updates import Trace, actor_exploration_update, actor_sign_update"),
        ("    else:\n        actor_exploration_update(",
         "    elif rates.step_kind == SIGN_STEP:\n"
         "        actor_sign_update(weights.actor, phi.indices, phi.values, phi.size,\n"
         "                          rates.actor_rate * (1.0 if step.delta > 0 else -1.0) * step.exploration)\n"
         "    else:\n        actor_exploration_update(")],
    "segctl/rl/learners/toy_sign.py": TOY_MODULE,
    "segctl/rl/learners/__init__.py": [('BUILTIN_MODULES = ("ac", "er_ac", "mlac", "mbac")',
                                        'BUILTIN_MODULES = ("ac", "er_ac", "mlac", "mbac", "toy_sign")')],
}


def patched_copy(root: Path) -> Path:
    """segctl copied under `root` with PATCH applied; each edited text must be found exactly once."""
    shutil.copytree(REPO / "segctl", root / "segctl", ignore=shutil.ignore_patterns("__pycache__"))
    for name, edits in PATCH.items():
        path = root / name
        if isinstance(edits, str):
            path.write_text(edits)
            continue
        text = path.read_text()
        for old, new in edits:
            assert text.count(old) == 1, f"{name}: {old!r} is not where docs/learners.md says"
            text = text.replace(old, new)
        path.write_text(text)
    return root


def segctl_of(copy: Path, runs: Path, *args: object, interpreted: bool = True) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(copy), SEGCTL_RUNS_DIR=str(runs), XDG_CACHE_HOME=str(copy / "cache"), COLUMNS="200")
    if interpreted:
        env["NUMBA_DISABLE_JIT"] = "1"
    return subprocess.run([sys.executable, *map(str, args)], cwd=copy, env=env, capture_output=True, text=True,
                          timeout=300)


def test_a_learner_with_its_own_per_step_update_touches_the_files_the_docs_name(tmp_path: Path) -> None:
    documented = re.search(r"has a new per-step actor update \| \*\*(\d+)\*\*", (REPO / "docs" / "learners.md").read_text())
    assert documented and int(documented.group(1)) == len(PATCH), "docs/learners.md counts another number of files"
    copy = patched_copy(tmp_path / "copy")
    runs = tmp_path / "runs"

    compiled = segctl_of(copy, runs, "-c", (
        "import numpy as np; from segctl.rl.kernel.updates import actor_sign_update\n"
        "actor = np.zeros(5); actor_sign_update(actor, np.array([1, 3]), np.array([0.5, 0.25]), 2, -0.2)\n"
        "print(actor.tolist(), len(actor_sign_update.signatures))"), interpreted=False)
    assert compiled.returncode == 0, compiled.stderr
    assert compiled.stdout.strip() == "[0.0, -0.1, 0.0, -0.05, 0.0] 1"  # compiled by numba, on its own

    config = ["--config", CONFIGS / "ac-link.toml", "--set", "trials=2", "--set", "eval_every=1"]
    for algorithm in ("toy-sign", "ac"):
        trained = segctl_of(copy, runs, "-m", "segctl.cli", "train-ac", *config, "--set", f"learning.algorithm={algorithm}")
        assert trained.returncode == 0, trained.stderr
    sign, plain = run_dirs(runs, "train-ac")
    assert '"algorithm": "toy-sign"' in (sign / "config.json").read_text()
    with np.load(sign / "policy.npz") as a, np.load(plain / "policy.npz") as b:
        actor_sign, actor_plain = a["actor"], b["actor"]
    # the same seed, the same exploration, the same first critic update: only the actor's step differs
    assert np.any(actor_sign != 0) and not np.allclose(actor_sign, actor_plain)
    evaluated = segctl_of(copy, runs, "-m", "segctl.cli", "evaluate", sign.name, "--set", "random_starts=0")
    assert evaluated.returncode == 0, evaluated.stderr
