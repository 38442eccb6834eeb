"""The written-out backpropagation (segctl/sae/backprop.py) against torch's autograd."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from segctl.config import SaeConfig, validate_config
from segctl.errors import InputError
from segctl.sae.backprop import Workspace, chain_cost_and_gradient
from segctl.sae.cost import reconstruction_cost
from segctl.sae.model import activation_module
from segctl.sae.train import train_sae
from tests.test_sae import correlated_states

ACTIVATIONS = ["sigmoid", "tanh", "relu", "elu", "identity"]


@pytest.mark.parametrize("activation", ACTIVATIONS)
@pytest.mark.parametrize("form", ["mean", "eq-2.2.30"])
def test_chain_gradient_equals_autograd(activation: str, form: str) -> None:
    torch.manual_seed(3)
    sizes = [4, 30, 3, 30, 4]  # narrow -> wide -> code -> wide -> output, as the thesis's network
    layers = [nn.Linear(a, b).double() for a, b in zip(sizes[:-1], sizes[1:])]
    names = [activation, "identity", activation, "identity"]
    inputs = torch.randn(40, 4, dtype=torch.float64)
    targets = torch.randn(40, 4, dtype=torch.float64)
    weights = torch.tensor([1.0, 2.0, 0.5, 3.0], dtype=torch.float64)
    with torch.no_grad():  # move the biases off zero so relu and elu see both sides
        for layer in layers:
            layer.bias.uniform_(-1.0, 1.0)

    x = inputs
    for layer, name in zip(layers, names):
        x = activation_module(name)(layer(x))
    expected_cost = reconstruction_cost(x, targets, weights, form) * 0.25
    expected_cost.backward()
    expected = [p.grad.clone() for layer in layers for p in layer.parameters()]
    for layer in layers:
        layer.zero_grad(set_to_none=True)

    cost = chain_cost_and_gradient(list(zip(layers, names)), inputs, targets, weights, form, 0.25, Workspace())
    found = [p.grad for layer in layers for p in layer.parameters()]
    assert float(cost) == pytest.approx(float(expected_cost), rel=1e-12)
    assert float(cost) > 0
    for want, got in zip(expected, found):
        assert want.abs().max() > 0
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("optimiser", ["sgd", "adam"])
def test_training_with_written_out_gradients_equals_autograd(optimiser: str) -> None:
    """The sae-thesis shape (sigmoid, full batch in chunks, float32) on a small network: same losses."""
    states = correlated_states(1200) * 3.0
    runs = {}
    for gradient in ("manual", "autograd"):
        config = validate_config(SaeConfig, {
            "layers": [4, 200, 3], "activation": "sigmoid", "normalisation": "none", "batch_size": "full",
            "chunk_size": 250, "dtype": "float32", "gradient": gradient, "input_noise": 0.01,
            "pretrain": {"optimiser": optimiser, "learning_rate": 1e-3, "iterations": [4, 4]},
            "finetune": {"optimiser": optimiser, "learning_rate": 1e-3, "iterations": 8},
        })
        records: list[dict] = []
        model = train_sae(states, config, records.append)
        runs[gradient] = (np.array([r["loss"] for r in records]), model.reconstruct(states))
    manual, autograd = runs["manual"], runs["autograd"]
    assert autograd[0][-1] < autograd[0][8]  # fine-tuning moved the loss
    np.testing.assert_allclose(manual[0], autograd[0], rtol=1e-4)
    np.testing.assert_allclose(manual[1], autograd[1], rtol=1e-4, atol=1e-5)


def test_manual_gradient_with_linear_path_is_refused() -> None:
    with pytest.raises(InputError, match="linear_path needs 'auto' or 'autograd'"):
        validate_config(SaeConfig, {"linear_path": True, "gradient": "manual"})
