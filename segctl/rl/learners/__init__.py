"""The learner table: everything segctl knows of each `learning.algorithm`, one module per learner.

A learner is a `Learner` record, registered under its name. The rest of segctl reads
only this table: config.py (the name, the `[learner]` options, the checks), the trainer
(which actor step real trials take, the arrays the checkpoint adds, the work between
trials), the memory estimate, and the report (label and colour).

Every learner shares the compiled real trial of rl/kernel/actor_critic.py (Algorithm 1's TD
error, trace and critic update) and picks its actor step there (`online_actor`); what
makes it different runs between real trials (`between_trials`), in its own compiled
functions, on its own arrays. A new learner is one module that calls `register`:

    register(Learner(name="my-ac", description="...", colour="tab:red",
                     options=MyOptions, arrays=my_arrays, between_trials=my_step))

Learner modules stay light to import (their kernels are imported inside their hooks),
so validating a config costs no compilation.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

from pydantic import BaseModel, ValidationError

from segctl.errors import shorten
from segctl.rl.kernel.records import STEP_KINDS

if TYPE_CHECKING:
    import numpy as np

    from segctl.config import TrainAcConfig
    from segctl.memory import Need
    from segctl.rl.kernel.actor_critic import ActorCritic, TrialResult

ONLINE_ACTORS = tuple(kind for kind in STEP_KINDS if kind != "lookahead")
"""The actor steps a learner's real trials may take (rl/kernel/records.py; the lookahead through mbac's
model is for imagined trials only): a new per-step update adds its kind there."""
BUILTIN_MODULES = ("ac", "er_ac", "mlac", "mbac")
FALLBACK_COLOUR = "tab:gray"


class BetweenTrials(NamedTuple):
    """What a learner's work between two real trials may read and change."""

    learner: ActorCritic  # weights, the learner's arrays (learner.arrays), the compiled records
    trial: TrialResult  # the real trial just run
    rng: np.random.Generator  # the trainer's seeded generator (its draws are part of the checkpoint)
    config: TrainAcConfig
    trials_done: int  # real trials so far, this one included


@dataclass(frozen=True)
class Learner:
    """One `learning.algorithm`: what the rest of segctl needs to know of it."""

    name: str
    description: str  # one line, for the config's help and error messages
    colour: str  # the report's colour for its runs
    online_actor: str = "exploration"  # one of ONLINE_ACTORS: the kernel's step kind for its real trials
    replay: Literal["never", "optional", "required"] = "never"  # the shared [replay] section (rl/kernel/replay.py)
    options: type[BaseModel] | None = None  # its own [learner] table
    check: Callable[[TrainAcConfig], None] | None = None  # raises ValueError for a config it cannot run
    check_on_code: Callable[[TrainAcConfig], None] | None = None  # the same, for a run on a code (--encoder)
    arrays: Callable[[TrainAcConfig], dict[str, tuple[int, ...]]] | None = None  # its checkpoint arrays
    memory: Callable[[TrainAcConfig], list[Need]] | None = None  # their (and its scratch's) memory
    between_trials: Callable[[BetweenTrials], dict[str, Any]] | None = None  # returns extra metrics
    # the share of the next real trial's exploration it takes (1: all of it; the generator's draws are the same)
    exploration_scale: Callable[[ActorCritic, TrainAcConfig], float] | None = None

    def __post_init__(self) -> None:
        if self.online_actor not in ONLINE_ACTORS:
            raise ValueError(f"learner {self.name!r}: online_actor must be one of {ONLINE_ACTORS}")

    def parsed_options(self, config: TrainAcConfig) -> BaseModel | None:
        """The config's `[learner]` table as this learner's options model (None if it has none)."""
        if self.options is None:
            return None
        try:
            return self.options.model_validate(config.learner)
        except ValidationError as error:
            problems = "; ".join(f"learner.{'.'.join(map(str, e['loc']))}: {e['msg'].removeprefix('Value error, ')} "
                                 f"(got {shorten(e.get('input'))})" for e in error.errors())
            raise ValueError(f"[learner] options of {self.name!r}: {problems}") from None

    def array_shapes(self, config: TrainAcConfig) -> dict[str, tuple[int, ...]]:
        return {} if self.arrays is None else self.arrays(config)


_TABLE: dict[str, Learner] = {}


def register(learner: Learner) -> Learner:
    """Add a learner to the table (a second registration under the same name replaces the first)."""
    _TABLE[learner.name] = learner
    return learner


def unregister(name: str) -> None:
    _TABLE.pop(name, None)


def learner_names() -> list[str]:
    return list(_TABLE)


def learner_for(name: str) -> Learner:
    """The registered learner called `name`; ValueError naming the choices otherwise."""
    if name not in _TABLE:
        raise ValueError(f"learning.algorithm = {name!r} is not a learner; choose from {learner_names()}")
    return _TABLE[name]


def learner_colour(name: str) -> str:
    """The report's colour for a run of `name` (grey for a learner this installation does not know)."""
    return _TABLE[name].colour if name in _TABLE else FALLBACK_COLOUR


# The built-in learners register themselves, in this order (after the table exists: they import it).
for _module in BUILTIN_MODULES:
    importlib.import_module(f"segctl.rl.learners.{_module}")
