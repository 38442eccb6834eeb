"""The one rule every config model follows, whatever its module.

- Unknown keys are errors (a typo names the key instead of being ignored).
- Types are strict: `true` is not a number and 1 is not a boolean.
- Every float is finite and at most `MAX_MAGNITUDE` in size: NaN, infinity or 1e300
  would pass a `gt=0` check and crash a run long after it was claimed.
- Seeds are what numpy's generators accept from everyone alike: 0 to 2**32 - 1.

Sizes, counts and durations carry their own upper bounds where they are declared.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

MAX_MAGNITUDE = 1e9
"""No setting of segctl is meaningful beyond this (in SI units)."""

Seed = Annotated[int, Field(ge=0, le=2**32 - 1, description="random seed, 0 to 2**32 - 1")]


def _too_large(value: Any) -> float | None:
    """The first float in `value` (a number or nested lists of them) beyond MAX_MAGNITUDE."""
    if isinstance(value, float):
        return value if math.isfinite(value) and abs(value) > MAX_MAGNITUDE else None
    if isinstance(value, (list, tuple)):
        for item in value:
            found = _too_large(item)
            if found is not None:
                return found
    return None


class StrictModel(BaseModel):
    """Base of every config model: unknown keys, loose types and unbounded floats are errors."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    @field_validator("*", mode="after")
    @classmethod
    def _bounded(cls, value: Any, info: ValidationInfo) -> Any:
        found = _too_large(value)
        if found is not None:
            raise ValueError(f"{found:g} is beyond {MAX_MAGNITUDE:g}, the largest value any setting takes")
        return value
