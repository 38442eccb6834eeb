"""Backpropagation written out for a chain of dense layers (Eq. 2.2.31 to 2.2.33), without
autograd's graph.

Autograd keeps every intermediate of the forward pass and walks a graph of small kernels
back; for the thesis's 4-10000-3-10000-4 network that is about twice the passes over the
20,000 x 10,000 activations the gradient needs. Here each layer's output is kept once, the
activation's derivative is taken from that output (sigmoid: h (1 - h), Eq. 2.2.25; tanh:
1 - h^2), and each weight gradient is one matrix product in whichever orientation is the
fast one for a skinny layer (4 or 3 units against 10,000). The result equals autograd's to
float rounding (tests: gradients and a short training run against the autograd path).

A chain is a list of (nn.Linear, activation name): layer l computes
h_l = activation_l(W_l h_{l-1} + b_l), h_0 the (possibly noisy) input.
"""

from __future__ import annotations

import torch
from torch import nn

from segctl.sae.cost import reconstruction_cost

Chain = list[tuple[nn.Linear, str]]


def activate(name: str, z: torch.Tensor) -> torch.Tensor:
    """The activation in place on a fresh pre-activation (Eq. 2.2.23 for sigmoid)."""
    if name == "sigmoid":
        return z.sigmoid_()
    if name == "tanh":
        return z.tanh_()
    if name == "relu":
        return z.relu_()
    if name == "elu":
        return torch.nn.functional.elu_(z)
    if name == "identity":
        return z
    raise ValueError(f"unknown activation {name!r}")


def activation_backward(name: str, grad_output: torch.Tensor, output: torch.Tensor) -> torch.Tensor:
    """dcost/dz from dcost/dh and h = activation(z), using only the output h."""
    if name == "sigmoid":
        return torch.ops.aten.sigmoid_backward(grad_output, output)  # g h (1 - h), Eq. 2.2.25
    if name == "tanh":
        return torch.ops.aten.tanh_backward(grad_output, output)  # g (1 - h^2)
    if name == "relu":
        return torch.ops.aten.threshold_backward(grad_output, output, 0.0)
    if name == "elu":  # elu'(z) = h + 1 where z < 0, 1 elsewhere
        return torch.ops.aten.elu_backward(grad_output, 1.0, 1.0, 1.0, True, output)
    if name == "identity":
        return grad_output
    raise ValueError(f"unknown activation {name!r}")


def chain_forward(chain: Chain, x: torch.Tensor) -> list[torch.Tensor]:
    """Every layer's output, input first: [h_0, h_1, ..., h_L]."""
    outputs = [x]
    for layer, activation in chain:
        outputs.append(activate(activation, torch.addmm(layer.bias, outputs[-1], layer.weight.T)))
    return outputs


@torch.no_grad()
def chain_backward(chain: Chain, outputs: list[torch.Tensor], grad_output: torch.Tensor) -> None:
    """Add dcost/dW and dcost/db of every layer to .grad, given dcost/dh_L."""
    grad = grad_output
    for index in range(len(chain) - 1, -1, -1):
        layer, activation = chain[index]
        delta = activation_backward(activation, grad, outputs[index + 1])
        below = outputs[index]
        if layer.weight.grad is None:
            layer.weight.grad = torch.zeros_like(layer.weight)
            layer.bias.grad = torch.zeros_like(layer.bias)
        if layer.out_features > layer.in_features:  # (in x n)(n x out) is the fast product for a wide output
            layer.weight.grad.add_(torch.mm(below.T, delta).T)
        else:
            layer.weight.grad.addmm_(delta.T, below)
        layer.bias.grad.add_(delta.sum(dim=0))
        if index > 0:
            grad = torch.mm(delta, layer.weight)


@torch.no_grad()
def chain_cost_and_gradient(
    chain: Chain, inputs: torch.Tensor, targets: torch.Tensor, variable_weights: torch.Tensor | None,
    form: str, share: float,
) -> torch.Tensor:
    """The reconstruction cost of one chunk times `share`, its gradient added to the layers' .grad.

    The value is `reconstruction_cost`'s, computed by the same kernels as the autograd path
    (an optimiser with a line search branches on the last bit of it); `share` is the chunk's
    part of the whole batch.
    """
    outputs = chain_forward(chain, inputs)
    cost = reconstruction_cost(outputs[-1], targets, variable_weights, form) * share
    grad = outputs[-1] - targets  # d/dx^ of "mean": 2 w (x^ - x) / (m d); of Eq. 2.2.30: w (x^ - x) / m
    if variable_weights is not None:
        grad.mul_(variable_weights)
    grad.mul_(share / grad.shape[0] if form == "eq-2.2.30" else 2.0 * share / grad.numel())
    chain_backward(chain, outputs, grad)
    return cost
