"""Backpropagation written out for a chain of dense layers: the gradients of Eq. 2.2.31 and
2.2.32 (the forward pass is Eq. 2.2.26 and 2.2.27), without autograd's graph.

Autograd keeps every intermediate of the forward pass and walks a graph of small kernels
back; for the thesis's 4-10000-3-10000-4 network that is about twice the passes over the
20,000 x 10,000 activations the gradient needs. Here each layer's output is kept once, the
activation's derivative is taken from that output (sigmoid: h (1 - h), Eq. 2.2.25; tanh:
1 - h^2), and each weight gradient is one matrix product in whichever orientation is the
fast one for a skinny layer (4 or 3 units against 10,000). Every chunk-sized array lives in a
`Workspace` that the next chunk reuses: allocating 10 MB arrays afresh for every chunk made the
operating system hand out (and fault in) new pages each time, a third of the run. The result
equals autograd's to float rounding (tests: gradients and a short training run against the
autograd path).

A chain is a list of (nn.Linear, activation name): layer l computes
h_l = activation_l(W_l h_{l-1} + b_l), h_0 the (possibly noisy) input.
"""

from __future__ import annotations

import torch
from torch import nn

from segctl.sae.cost import cost_of_error

Chain = list[tuple[nn.Linear, str]]


class Workspace:
    """Arrays kept from one chunk to the next, by role and shape (the last chunk may be shorter)."""

    def __init__(self) -> None:
        self.arrays: dict[tuple[object, ...], torch.Tensor] = {}

    def get(self, role: object, shape: tuple[int, ...], like: torch.Tensor) -> torch.Tensor:
        key = (role, shape, like.dtype, like.device)
        array = self.arrays.get(key)
        if array is None:
            array = self.arrays[key] = torch.empty(shape, dtype=like.dtype, device=like.device)
        return array

    def with_ones(self, role: object, x: torch.Tensor) -> torch.Tensor:
        """[x, 1]: x with a column of ones appended."""
        out = self.get(role, (x.shape[0], x.shape[1] + 1), x)
        out[:, :-1].copy_(x)
        out[:, -1].fill_(1.0)
        return out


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


def activation_backward(name: str, grad: torch.Tensor, output: torch.Tensor) -> torch.Tensor:
    """dcost/dz from dcost/dh and h = activation(z), in place in `grad`, using only the output h."""
    aten = torch.ops.aten
    if name == "sigmoid":  # g h (1 - h), Eq. 2.2.25
        return aten.sigmoid_backward.grad_input(grad, output, grad_input=grad)
    if name == "tanh":  # g (1 - h^2)
        return aten.tanh_backward.grad_input(grad, output, grad_input=grad)
    if name == "relu":
        return aten.threshold_backward.grad_input(grad, output, 0.0, grad_input=grad)
    if name == "elu":  # elu'(z) = h + 1 where z < 0, 1 elsewhere
        return aten.elu_backward.grad_input(grad, 1.0, 1.0, 1.0, True, output, grad_input=grad)
    if name == "identity":
        return grad
    raise ValueError(f"unknown activation {name!r}")


def widens(layer: nn.Linear) -> bool:
    """A layer from a few units to many (4 -> 10,000): its bias rides in the product as a column of ones."""
    return layer.out_features > layer.in_features


def chain_forward(chain: Chain, x: torch.Tensor, workspace: Workspace) -> list[torch.Tensor]:
    """Every layer's output, input first: [h_0, h_1, ..., h_L].

    A widening layer computes [h, 1] [W b]^T, one product, where addmm would add the bias to the
    n x 10,000 result in a second pass.
    """
    outputs = [x]
    for index, (layer, activation) in enumerate(chain):
        z = workspace.get(("z", index), (x.shape[0], layer.out_features), x)
        if widens(layer):
            weights = workspace.with_ones(("weights", index), layer.weight)  # [W b], b set below
            weights[:, -1].copy_(layer.bias)
            torch.mm(workspace.with_ones(("input", index), outputs[-1]), weights.T, out=z)
        else:
            torch.addmm(layer.bias, outputs[-1], layer.weight.T, out=z)
        outputs.append(activate(activation, z))
    return outputs


@torch.no_grad()
def chain_backward(chain: Chain, outputs: list[torch.Tensor], grad_output: torch.Tensor, workspace: Workspace) -> None:
    """Add dcost/dW and dcost/db of every layer to .grad, given dcost/dh_L (overwritten)."""
    grad = grad_output
    for index in range(len(chain) - 1, -1, -1):
        layer, activation = chain[index]
        delta = activation_backward(activation, grad, outputs[index + 1])
        below = outputs[index]
        if layer.weight.grad is None:
            layer.weight.grad = torch.zeros_like(layer.weight)
            layer.bias.grad = torch.zeros_like(layer.bias)
        if widens(layer):  # [h, 1]^T delta: the weight and the bias gradient in one (in + 1) x n x out product
            both = workspace.get(("both", index), (layer.in_features + 1, layer.out_features), delta)
            torch.mm(workspace.with_ones(("input", index), below).T, delta, out=both)
            layer.weight.grad.add_(both[:-1].T)
            layer.bias.grad.add_(both[-1])
        else:
            layer.weight.grad.addmm_(delta.T, below)
            layer.bias.grad.add_(delta.sum(dim=0))
        if index > 0:
            grad = torch.mm(delta, layer.weight, out=workspace.get(("grad", index), tuple(below.shape), delta))


@torch.no_grad()
def chain_cost_and_gradient(
    chain: Chain, inputs: torch.Tensor, targets: torch.Tensor, variable_weights: torch.Tensor | None,
    form: str, share: float, workspace: Workspace,
) -> torch.Tensor:
    """The reconstruction cost of one chunk times `share`, its gradient added to the layers' .grad.

    The value is `reconstruction_cost`'s, computed by the same kernels as the autograd path's
    (an optimiser with a line search branches on the last bit of it); `share` is the chunk's
    part of the whole batch.
    """
    outputs = chain_forward(chain, inputs, workspace)
    grad = torch.sub(outputs[-1], targets, out=workspace.get("error", tuple(targets.shape), targets))
    cost = cost_of_error(grad, variable_weights, form, workspace.get("squared", tuple(targets.shape), targets)) * share
    if variable_weights is not None:  # d/dx^ of "mean": 2 w (x^ - x) / (m d); of Eq. 2.2.30: w (x^ - x) / m
        grad.mul_(variable_weights)
    grad.mul_(share / grad.shape[0] if form == "eq-2.2.30" else 2.0 * share / grad.numel())
    chain_backward(chain, outputs, grad, workspace)
    return cost
