"""The frozen encoder of a completed train-sae run, for a learner on the code (Algorithm 3).

Between the run store and the science: it reads a train-sae run's model and stored code
ranges and checks them against the learner's grid, so a command or a benchmark gets arrays
the compiled learner can use, or an InputError naming the run.
"""

from __future__ import annotations

import math
from typing import Any

from segctl.config import TrainAcConfig
from segctl.errors import InputError, shorten
from segctl.runs import Run
from segctl.sae.encoder_kernel import EncoderArrays


def load_encoder(model_run: Run, config: TrainAcConfig) -> tuple[EncoderArrays, list[tuple[float, float]] | None]:
    """The frozen encoder of a completed train-sae run, checked against the learner's grid."""
    from segctl.sae.model import load_model

    model, description = load_model(model_run.path)
    if model.layers[0] != 4:
        raise InputError(f"encoder {model_run.id} takes {model.layers[0]} inputs; the segway state has 4")
    dims = len(config.features.counts) - len(config.input_memory)  # the memory's entries come after the code's
    if model.code_size != dims:
        raise InputError(
            f"encoder {model_run.id} has a {model.code_size}-D code but features.counts has {dims} entries"
        )
    ranges = stored_code_ranges(model_run, description.get("code_ranges"), dims)
    if config.features.ranges == "auto" and not ranges:
        raise InputError(f"features.ranges = 'auto' but encoder {model_run.id} stored no code ranges")
    return model.encoder_arrays(), ranges


def stored_code_ranges(model_run: Run, stored: Any, dims: int) -> list[tuple[float, float]] | None:
    """model.json's code ranges (the 1 and 99 % points of each code variable), checked: an InputError
    names the run unless they are `dims` pairs of finite numbers, low below high."""
    if not stored:
        return None
    try:
        ranges = [(float(r["p01"]), float(r["p99"])) for r in stored]
    except (TypeError, KeyError, ValueError):
        raise InputError(f"encoder {model_run.id}: model.json's code_ranges are not pairs of numbers "
                         "(p01, p99)") from None
    if len(ranges) != dims or not all(math.isfinite(low) and math.isfinite(high) and low < high for low, high in ranges):
        raise InputError(f"encoder {model_run.id}: model.json's code_ranges must be {dims} finite ranges, low < high; "
                         f"got {shorten(str(stored), 120)}")
    return ranges
