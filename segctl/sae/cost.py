"""The auto-encoder's cost, Eq. 2.2.30: reconstruction error plus weight decay."""

from __future__ import annotations

import torch


def reconstruction_cost(
    output: torch.Tensor, target: torch.Tensor, variable_weights: torch.Tensor | None, form: str = "mean"
) -> torch.Tensor:
    """The first term of Eq. 2.2.30, (optionally per-variable weighted) squared errors.

    "eq-2.2.30": (1/m) sum_i 1/2 ||x^_i - x_i||^2, the thesis's scaling; "mean": the mean over all
    m x d elements, which is the same cost divided by d/2 (so it changes lambda's effect by d/2).
    """
    return cost_of_error(output - target, variable_weights, form)


def cost_of_error(
    error: torch.Tensor, variable_weights: torch.Tensor | None, form: str = "mean", scratch: torch.Tensor | None = None
) -> torch.Tensor:
    """`reconstruction_cost` from the error x^ - x (the written-out gradient needs the error anyway);
    `scratch`, an array of the error's shape, holds the squares instead of a fresh one."""
    squared = error**2 if scratch is None else torch.pow(error, 2, out=scratch)
    if variable_weights is not None:
        squared = squared * variable_weights
    if form == "eq-2.2.30":
        return 0.5 * squared.sum(dim=1).mean()
    return squared.mean()


def weight_decay_cost(weights: list[torch.Tensor], weight_decay: float) -> torch.Tensor:
    """The second term of Eq. 2.2.30: lambda/2 * sum of squared weights (biases excluded)."""
    return 0.5 * weight_decay * sum((w**2).sum() for w in weights)
