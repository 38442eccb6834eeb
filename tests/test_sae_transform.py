"""The asinh input transform (issue 24): hand-computed values, its inverse, and one encoder everywhere."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from segctl.config import SaeConfig
from segctl.sae.model import StackedAutoencoder, load_model, save_model
from segctl.sae.train import train_sae
from segctl.sae.transform import (
    asinh_forward,
    asinh_forward_array,
    asinh_inverse,
    asinh_scalar,
)


def test_hand_computed_values() -> None:
    scales = torch.tensor([0.02, 1.0, 0.2, 0.5], dtype=torch.float64)
    x = torch.tensor([[0.01, 3.0, -0.2, 0.0]], dtype=torch.float64)
    y = asinh_forward(x, scales)
    # 0.02 asinh(0.5) = 0.02 * ln(0.5 + sqrt(1.25)); asinh(3) = ln(3 + sqrt(10)); 0.2 asinh(-1) = -0.2 ln(1 + sqrt 2)
    expected = [0.02 * math.log(0.5 + math.sqrt(1.25)), math.log(3 + math.sqrt(10)), -0.2 * math.log(1 + math.sqrt(2)), 0.0]
    np.testing.assert_allclose(y.numpy()[0], expected, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(asinh_inverse(y, scales).numpy(), x.numpy(), rtol=1e-14)
    np.testing.assert_allclose(asinh_forward_array(x.numpy(), scales.numpy()), y.numpy(), rtol=1e-15)
    assert asinh_scalar(0.01, 0.02) == pytest.approx(expected[0], rel=1e-15)
    # small motions keep their size, large ones are compressed
    assert asinh_forward(torch.tensor([1e-4], dtype=torch.float64), torch.tensor([0.02]))[0] == pytest.approx(1e-4, rel=1e-5)
    assert float(asinh_forward(torch.tensor([3.0], dtype=torch.float64), torch.tensor([0.02], dtype=torch.float64))[0]) < 0.12


def trained(tmp_path) -> StackedAutoencoder:
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-3, 3, 500) * rng.uniform(0, 1, 500) ** 4, rng.normal(0, 2, 500),
                              rng.normal(0, 3, 500), rng.normal(0, 5, 500)])
    config = SaeConfig.model_validate({"layers": [4, 8, 3], "input_transform": "asinh",
                                       "transform_scales": [0.02, 1.0, 0.2, 0.5], "pretrain": {"iterations": [2, 2]},
                                       "finetune": {"iterations": 3}, "dtype": "float64"})
    model = train_sae(states, config)
    save_model(model, tmp_path)
    return model, states


def test_the_model_the_file_and_the_learners_encoder_agree(tmp_path) -> None:
    model, states = trained(tmp_path)
    loaded, description = load_model(tmp_path)
    assert description["input_transform"] == "asinh" and description["transform_scales"] == [0.02, 1.0, 0.2, 0.5]
    np.testing.assert_allclose(loaded.encode(states), model.encode(states), rtol=1e-12)
    np.testing.assert_allclose(model.encoder_arrays().encode(states), model.encode(states), rtol=1e-10, atol=1e-12)
    # the standardisation is fitted on the transformed states
    transformed = asinh_forward_array(states, np.array([0.02, 1.0, 0.2, 0.5]))
    np.testing.assert_allclose(model.input_mean.numpy(), transformed.mean(axis=0), rtol=1e-12)
    reconstructed = model.reconstruct(states)
    assert np.isfinite(reconstructed).all() and reconstructed.shape == states.shape


def test_a_damaged_transform_in_model_json_is_refused(tmp_path) -> None:
    import json

    from segctl.errors import InputError

    trained(tmp_path)
    description = json.loads((tmp_path / "model.json").read_text())
    (tmp_path / "model.json").write_text(json.dumps({**description, "transform_scales": [0.02, -1, 0.2, 0.5]}))
    with pytest.raises(InputError, match="is not 'asinh' with 4 positive scales"):
        load_model(tmp_path)
