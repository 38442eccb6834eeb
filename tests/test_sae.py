"""The stacked auto-encoder: Algorithm 2, PCA equivalence, save/load, safe loading."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from segctl.config import SaeConfig, validate_config
from segctl.errors import InputError
from segctl.sae.metrics import Pca, Standardiser, reconstruction_figures
from segctl.sae.model import StackedAutoencoder, load_model, save_model
from segctl.sae.train import train_sae


def correlated_states(n: int = 2000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 3))
    mixing = np.array([[0.2, 1.0, 0.5, 2.0], [0.1, -3.0, 1.0, 0.5], [0.05, 0.5, -2.0, 1.0]])
    return latent @ mixing + 0.05 * rng.normal(size=(n, 4))


def test_linear_autoencoder_matches_pca3() -> None:
    states = correlated_states()
    config = validate_config(SaeConfig, {
        "layers": [4, 3], "activation": "identity", "batch_size": "full", "dtype": "float64",
        "pretrain": {"iterations": [0]},
        "finetune": {"optimiser": "lbfgs", "learning_rate": 1.0, "iterations": 30},
    })
    model = train_sae(states, config)
    standardiser = Standardiser.fit(states)
    ours = reconstruction_figures(states, model.reconstruct(states), standardiser)["mse"]
    pca = reconstruction_figures(states, Pca.fit(states).reconstruct(states), standardiser)["mse"]
    assert pca > 1e-4  # 3 components do not explain everything
    assert ours == pytest.approx(pca, rel=0.02)


def test_pretraining_then_finetuning_lowers_the_loss_monotonically() -> None:
    states = correlated_states(500)
    config = validate_config(SaeConfig, {
        "layers": [4, 8, 3], "activation": "sigmoid", "batch_size": "full", "dtype": "float64",
        "pretrain": {"optimiser": "sgd", "learning_rate": 0.05, "iterations": [30, 30]},
        "finetune": {"optimiser": "sgd", "learning_rate": 0.05, "iterations": 30},
    })
    records: list[dict] = []
    train_sae(states, config, records.append)
    phases = ["pretrain-1", "pretrain-2", "finetune"]
    assert [r["phase"] for r in records] == [p for p in phases for _ in range(30)]
    for phase in phases:
        losses = [r["loss"] for r in records if r["phase"] == phase]
        assert all(b <= a for a, b in zip(losses, losses[1:])), phase
        assert losses[-1] < losses[0]


def test_unrolled_decoder_starts_from_transposed_encoder() -> None:
    states = correlated_states(300)
    config = validate_config(SaeConfig, {
        "layers": [4, 6, 3], "batch_size": "full", "pretrain": {"iterations": [2, 2]}, "finetune": {"iterations": 0},
    })
    model = train_sae(states, config)
    torch.testing.assert_close(model.decoder_linear[0].weight, model.encoder_linear[1].weight.T)  # W3 = W2'
    torch.testing.assert_close(model.decoder_linear[1].weight, model.encoder_linear[0].weight.T)  # W4 = W1'


def test_save_load_round_trip_is_bit_exact(tmp_path: Path) -> None:
    states = correlated_states(300)
    config = validate_config(SaeConfig, {"layers": [4, 16, 3], "pretrain": {"iterations": [1, 1]}, "finetune": {"iterations": 2}})
    model = train_sae(states, config)
    save_model(model, tmp_path, {"code_ranges": []})
    loaded, description = load_model(tmp_path)
    assert description["layers"] == [4, 16, 3]
    for (name, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), name
    np.testing.assert_array_equal(model.encode(states), loaded.encode(states))


def test_shapes_and_normalisation() -> None:
    states = correlated_states(200) * np.array([1, 10, 100, 1000]) + np.array([0, 5, -5, 50])
    config = validate_config(SaeConfig, {"layers": [4, 10, 3], "pretrain": {"iterations": [0, 0]}, "finetune": {"iterations": 1}})
    model = train_sae(states, config)
    np.testing.assert_allclose(model.input_mean.numpy(), states.mean(axis=0))
    np.testing.assert_allclose(model.input_scale.numpy(), states.std(axis=0))
    assert model.encode(states).shape == (200, 3) and model.reconstruct(states).shape == (200, 4)
    z = model.normalise(torch.as_tensor(states)).double()
    np.testing.assert_allclose(z.mean(0).numpy(), 0, atol=1e-5)
    np.testing.assert_allclose(model.denormalise(z).numpy(), states, rtol=1e-5, atol=1e-3)
    arrays = model.encoder_arrays()
    np.testing.assert_allclose(arrays.encode(states), model.encode(states), rtol=1e-5, atol=1e-5)


def test_malicious_model_file_runs_no_code(tmp_path: Path) -> None:
    model = StackedAutoencoder([4, 5, 3])
    save_model(model, tmp_path)
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (Path.write_text, (marker, "code ran"))

    with open(tmp_path / "model.pt", "wb") as handle:
        pickle.dump(Exploit(), handle)
    with pytest.raises(InputError, match="corrupt or not a plain state_dict"):
        load_model(tmp_path)
    assert not marker.exists()
    (tmp_path / "model.pt").write_bytes(b"\x00garbage")
    with pytest.raises(InputError, match="corrupt"):
        load_model(tmp_path)


def test_linear_path_starts_as_pca3_and_exports_to_the_learners_encoder(tmp_path: Path) -> None:
    """linear_path: before any training the model is PCA-3 exactly; trained, the compiled encoder equals torch's."""
    rng = np.random.default_rng(3)
    mixing = rng.normal(size=(4, 4))
    states = np.tanh(rng.normal(size=(3000, 4))) @ mixing + np.array([0.1, 2.0, -0.3, 5.0])
    untrained = validate_config(SaeConfig, {"layers": [4, 16, 3], "linear_path": True,
                                            "pretrain": {"iterations": [0, 0]}, "finetune": {"iterations": 0}})
    model = train_sae(states, untrained)
    np.testing.assert_allclose(model.reconstruct(states), Pca.fit(states).reconstruct(states), rtol=1e-5, atol=1e-5)
    trained = validate_config(SaeConfig, {"layers": [4, 16, 3], "linear_path": True, "dtype": "float64",
                                          "pretrain": {"iterations": [1, 1]}, "finetune": {"iterations": 5}})
    model = train_sae(states, trained)
    assert np.abs(model.encoder_gate.detach().numpy()).max() > 1e-3  # the network's part was switched on
    np.testing.assert_allclose(model.encoder_arrays().encode(states[:50]), model.encode(states[:50]), rtol=1e-9, atol=1e-9)
    save_model(model, tmp_path)
    loaded, description = load_model(tmp_path)
    assert description["linear_path"] is True
    np.testing.assert_array_equal(loaded.encode(states[:20]), model.encode(states[:20]))
    with pytest.raises(InputError, match="normalisation = 'standard'"):
        validate_config(SaeConfig, {"linear_path": True, "normalisation": "none"})


def test_cost_matches_eq_2_2_30_on_a_hand_computed_case() -> None:
    """Two samples of the 4-D state; errors (1, 0, 0, 0) and (0, 2, 0, 0); weights W = [[1, 2], [3, 0]], lambda 0.1.

    Eq. 2.2.30: (1/m) sum_i 1/2 ||e_i||^2 = (1/2)(1/2 * 1 + 1/2 * 4) = 1.25, plus lambda/2 sum W^2 =
    0.05 * 14 = 0.7. The element mean is 5/8 = 0.625 (the same cost divided by d/2 = 2).
    """
    from segctl.sae.cost import reconstruction_cost, weight_decay_cost

    output = torch.tensor([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0]], dtype=torch.float64)
    target = torch.zeros_like(output)
    assert float(reconstruction_cost(output, target, None, "eq-2.2.30")) == pytest.approx(1.25, abs=1e-15)
    assert float(reconstruction_cost(output, target, None, "mean")) == pytest.approx(0.625, abs=1e-15)
    weights = [torch.tensor([[1.0, 2.0], [3.0, 0.0]], dtype=torch.float64)]
    assert float(weight_decay_cost(weights, 0.1)) == pytest.approx(0.7, abs=1e-15)
    states = correlated_states(400)
    for cost in ("mean", "eq-2.2.30"):  # a network trains under either
        config = validate_config(SaeConfig, {"layers": [4, 3], "activation": "identity", "cost": cost, "dtype": "float64",
                                             "pretrain": {"iterations": [0]}, "finetune": {"iterations": 2}})
        losses: list[float] = []
        train_sae(states, config, on_iteration=lambda record: losses.append(record["loss"]))
        assert losses[-1] < losses[0]
