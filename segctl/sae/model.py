"""The stacked auto-encoder (thesis Section 2.2.3, Chapter 4) as a torch module.

Encoder sizes come from the config, e.g. [4, 10000, 3]; the decoder mirrors them. Hidden
layers use the configured activation (sigmoid as in the thesis, Eq. 2.2.23 and 2.2.25,
or a modern one); the code layer and the output layer are linear. The input
normalisation is fitted on the training data and stored as buffers, so a saved model
maps physical states to codes and back on its own.

On disk: `model.pt` holds the state_dict only (read with `weights_only=True`, so a file
from elsewhere cannot run code) and `model.json` the architecture and normalisation.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from segctl.errors import InputError
from segctl.files import load_torch, read_json, write_json_atomic, write_torch_atomic
from segctl.sae.activations import ACTIVATION_NAMES
from segctl.sae.encoder_kernel import EncoderArrays
from segctl.sae.transform import asinh_forward, asinh_inverse

MODEL_FORMAT = 1
_TORCH_ACTIVATIONS = {"sigmoid": nn.Sigmoid, "tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "identity": nn.Identity}
assert set(_TORCH_ACTIVATIONS) == set(ACTIVATION_NAMES)


def activation_module(name: str) -> nn.Module:
    return _TORCH_ACTIVATIONS[name]()


class StackedAutoencoder(nn.Module):
    """Encoder layers[0] -> ... -> layers[-1] (the code), decoder mirrored back to layers[0]."""

    def __init__(self, layers: list[int], activation: str = "sigmoid", linear_path: bool = False,
                 transform_scales: list[float] | None = None):
        super().__init__()
        # the asinh input transform's scales (sae/transform.py), or None: not a buffer, so that
        # model.pt keeps its shape; model.json holds them
        self.transform_scales = None if transform_scales is None else list(map(float, transform_scales))
        if len(layers) < 2:
            raise ValueError("an auto-encoder needs at least an input and a code size")
        self.layers = list(layers)
        self.activation_name = activation
        self.linear_path = linear_path
        if linear_path:  # code = P z + g_e * net(z), reconstruction = P' code + g_d * net'(code)
            self.encoder_skip = nn.Linear(layers[0], layers[-1], bias=False)
            self.decoder_skip = nn.Linear(layers[-1], layers[0], bias=False)
            self.encoder_gate = nn.Parameter(torch.zeros(layers[-1]))
            self.decoder_gate = nn.Parameter(torch.zeros(layers[0]))
        self.encoder_linear = nn.ModuleList(nn.Linear(a, b) for a, b in zip(layers[:-1], layers[1:]))
        reversed_sizes = layers[::-1]
        self.decoder_linear = nn.ModuleList(nn.Linear(a, b) for a, b in zip(reversed_sizes[:-1], reversed_sizes[1:]))
        self.activation = activation_module(activation)
        self.register_buffer("input_mean", torch.zeros(layers[0], dtype=torch.float64))
        self.register_buffer("input_scale", torch.ones(layers[0], dtype=torch.float64))

    @property
    def code_size(self) -> int:
        return self.layers[-1]

    def set_normalisation(self, mean: np.ndarray, scale: np.ndarray) -> None:
        self.input_mean.copy_(torch.as_tensor(mean, dtype=torch.float64))
        self.input_scale.copy_(torch.as_tensor(scale, dtype=torch.float64))

    def transform(self, states: torch.Tensor) -> torch.Tensor:
        """The input transform of physical states (float64), or the states themselves."""
        if self.transform_scales is None:
            return states.double()
        return asinh_forward(states.double(), torch.tensor(self.transform_scales, dtype=torch.float64))

    def normalise(self, states: torch.Tensor) -> torch.Tensor:
        return ((self.transform(states) - self.input_mean) / self.input_scale).to(self.encoder_linear[0].weight.dtype)

    def denormalise(self, values: torch.Tensor) -> torch.Tensor:
        transformed = values.double() * self.input_scale + self.input_mean
        if self.transform_scales is None:
            return transformed
        return asinh_inverse(transformed, torch.tensor(self.transform_scales, dtype=torch.float64))

    def _through(self, layers: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
        """Eq. 2.2.26 and 2.2.27 layer by layer; the last layer (code or output) is linear."""
        for i, layer in enumerate(layers):
            x = layer(x)
            if i < len(layers) - 1:
                x = self.activation(x)
        return x

    def encode_normalised(self, z: torch.Tensor) -> torch.Tensor:
        code = self._through(self.encoder_linear, z)
        return self.encoder_skip(z) + self.encoder_gate * code if self.linear_path else code

    def decode_normalised(self, code: torch.Tensor) -> torch.Tensor:
        output = self._through(self.decoder_linear, code)
        return self.decoder_skip(code) + self.decoder_gate * output if self.linear_path else output

    @torch.no_grad()
    def start_at_pca(self, components: np.ndarray) -> None:
        """The linear path at PCA's k components (rows, on the normalised inputs), the network's part off:
        until training moves the gates, the model is PCA-k exactly."""
        if not self.linear_path:
            raise ValueError("start_at_pca needs linear_path = True")
        weights = torch.as_tensor(np.asarray(components), dtype=self.encoder_skip.weight.dtype)
        self.encoder_skip.weight.copy_(weights)
        self.decoder_skip.weight.copy_(weights.T)
        self.encoder_gate.zero_()
        self.decoder_gate.zero_()

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Reconstruction in normalised units."""
        return self.decode_normalised(self.encode_normalised(z))

    @torch.no_grad()
    def encode(self, states: np.ndarray) -> np.ndarray:
        """Codes of physical states (N, 4) -> (N, code)."""
        return self.encode_normalised(self.normalise(torch.as_tensor(states))).double().cpu().numpy()

    @torch.no_grad()
    def reconstruct(self, states: np.ndarray) -> np.ndarray:
        """Physical states through the whole network, in physical units."""
        return self.denormalise(self.forward(self.normalise(torch.as_tensor(states)))).cpu().numpy()

    def encoder_arrays(self) -> EncoderArrays:
        """The encoder as plain float64 arrays for the learner's compiled loop."""
        layers = [
            (layer.weight.detach().double().cpu().numpy(), layer.bias.detach().double().cpu().numpy())
            for layer in self.encoder_linear
        ]
        skip = None
        if self.linear_path:  # the gate scales the last (linear) layer's rows: fold it into them
            gate = self.encoder_gate.detach().double().cpu().numpy()
            weights, biases = layers[-1]
            layers[-1] = (weights * gate[:, None], biases * gate)
            skip = self.encoder_skip.weight.detach().double().cpu().numpy()
        return EncoderArrays.from_layers(
            layers, self.activation_name, self.input_mean.cpu().numpy(), self.input_scale.cpu().numpy(), skip,
            None if self.transform_scales is None else np.array(self.transform_scales),
        )

    def description(self) -> dict[str, Any]:
        return {
            "format": MODEL_FORMAT,
            "layers": self.layers,
            "activation": self.activation_name,
            "linear_path": self.linear_path,
            "input_transform": "none" if self.transform_scales is None else "asinh",
            "transform_scales": self.transform_scales,
            "input_mean": self.input_mean.tolist(),
            "input_scale": self.input_scale.tolist(),
            "dtype": str(self.encoder_linear[0].weight.dtype).removeprefix("torch."),
        }


def save_model(model: StackedAutoencoder, directory: Path, extra: dict[str, Any] | None = None) -> None:
    """model.pt (state_dict only) and model.json (architecture, normalisation, extras), atomically."""
    write_torch_atomic(directory / "model.pt", {k: v.detach().cpu() for k, v in model.state_dict().items()})
    write_json_atomic(directory / "model.json", {**model.description(), **(extra or {})})


MAX_LAYER_UNITS = 1_000_000


def load_model(directory: Path) -> tuple[StackedAutoencoder, dict[str, Any]]:
    """Rebuild a model from model.json and load model.pt with weights_only=True.

    The weights are checked against the described layers before the model is built, so
    a damaged model.json (say a layer of 10^12 units) is refused instead of allocated.
    """
    description_file, weights_file = directory / "model.json", directory / "model.pt"
    for file in (description_file, weights_file):
        if not file.is_file():
            raise InputError(f"{directory} has no {file.name}: not a completed train-sae run")
    description = read_json(description_file, "model description")
    layers, activation = description.get("layers"), description.get("activation")
    if description.get("format") != MODEL_FORMAT:
        raise InputError(f"{description_file} has model format {str(description.get('format'))[:40]!r}; this segctl reads {MODEL_FORMAT}")
    if (not isinstance(layers, list) or not 2 <= len(layers) <= 32
            or not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_LAYER_UNITS for n in layers)):
        raise InputError(f"{description_file}: layers {str(layers)[:80]} are not 2 to 32 sizes of 1 to {MAX_LAYER_UNITS} units")
    if activation not in ACTIVATION_NAMES:
        raise InputError(f"{description_file}: unknown activation {str(activation)[:40]!r}")
    linear_path = description.get("linear_path", False)
    if not isinstance(linear_path, bool):
        raise InputError(f"{description_file}: linear_path must be true or false")
    transform_scales = _transform_scales(description, description_file, layers[0])
    state = load_torch(weights_file, "model weights")
    expected = _state_shapes(layers, linear_path)
    found = {k: tuple(v.shape) for k, v in state.items()} if isinstance(state, dict) and all(
        isinstance(v, torch.Tensor) for v in state.values()) else None
    if found != expected:
        raise InputError(f"{weights_file} does not match the architecture in {description_file.name} (layers {layers})")
    if not all(torch.isfinite(v).all() for v in state.values()):
        raise InputError(f"{weights_file} holds non-finite weights")
    model = StackedAutoencoder(layers, activation, linear_path, transform_scales)
    if description.get("dtype") == "float64":
        model = model.double()
    model.load_state_dict(state)
    model.eval()
    return model, description


def _transform_scales(description: dict[str, Any], description_file: Path, inputs: int) -> list[float] | None:
    """model.json's input transform: None, or `inputs` positive finite scales (files before it: none)."""
    kind = description.get("input_transform", "none")
    if kind == "none":
        return None
    scales = description.get("transform_scales")
    if kind != "asinh" or not isinstance(scales, list) or len(scales) != inputs or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) and c > 0 for c in scales):
        raise InputError(f"{description_file}: input_transform {str(kind)[:20]!r} with transform_scales "
                         f"{str(scales)[:80]} is not 'asinh' with {inputs} positive scales")
    return [float(c) for c in scales]


def _state_shapes(layers: list[int], linear_path: bool = False) -> dict[str, tuple[int, ...]]:
    """The state_dict shapes of a StackedAutoencoder with these layers."""
    shapes: dict[str, tuple[int, ...]] = {}
    for part, sizes in (("encoder_linear", layers), ("decoder_linear", layers[::-1])):
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            shapes[f"{part}.{i}.weight"] = (b, a)
            shapes[f"{part}.{i}.bias"] = (b,)
    shapes["input_mean"] = shapes["input_scale"] = (layers[0],)
    if linear_path:
        shapes.update({"encoder_skip.weight": (layers[-1], layers[0]), "decoder_skip.weight": (layers[0], layers[-1]),
                       "encoder_gate": (layers[-1],), "decoder_gate": (layers[0],)})
    return shapes
