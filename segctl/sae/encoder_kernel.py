"""A frozen MLP encoder as flat arrays, evaluated inside the learner's compiled loop.

Algorithm 3, line 9 runs every new state through the auto-encoder's encoder. The torch
model is exported once to plain arrays (`EncoderArrays`), so the learner needs no torch
and no Python call per step. With no encoder, the arrays are empty and the observation
is the chosen columns of the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from segctl.compiled import kernel
from segctl.sae.activations import activation_code
from segctl.sae.transform import asinh_scalar


class EncoderRecord(NamedTuple):
    """An `EncoderArrays` packed for the compiled kernels."""

    weights: np.ndarray
    biases: np.ndarray
    shapes: np.ndarray
    activation: int
    input_mean: np.ndarray
    input_scale: np.ndarray
    skip: np.ndarray
    transform_scales: np.ndarray


@dataclass(frozen=True)
class EncoderArrays:
    """Layers y = act(W x + b), the last one linear; inputs transformed (optionally, c asinh(x / c),
    sae/transform.py) and standardised by (x - mean) / scale; optionally a linear path,
    code += skip @ standardised input."""

    weights: np.ndarray  # all W matrices, row-major, concatenated
    biases: np.ndarray  # all b vectors, concatenated
    shapes: np.ndarray  # (layers, 2): out, in of each layer
    activation: int
    input_mean: np.ndarray
    input_scale: np.ndarray
    skip: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (code, input) linear path, or empty
    transform_scales: np.ndarray = field(default_factory=lambda: np.zeros(0))  # asinh scales per input, or empty

    @classmethod
    def none(cls) -> "EncoderArrays":
        return cls(np.zeros(0), np.zeros(0), np.zeros((0, 2), dtype=np.int64), 0, np.zeros(0), np.ones(0))

    @classmethod
    def from_layers(
        cls, layers: list[tuple[np.ndarray, np.ndarray]], activation: str, mean: np.ndarray, scale: np.ndarray,
        skip: np.ndarray | None = None, transform_scales: np.ndarray | None = None,
    ) -> "EncoderArrays":
        return cls(
            np.concatenate([np.ascontiguousarray(w, dtype=np.float64).ravel() for w, _ in layers]),
            np.concatenate([np.asarray(b, dtype=np.float64) for _, b in layers]),
            np.array([w.shape for w, _ in layers], dtype=np.int64),
            activation_code(activation),
            np.asarray(mean, dtype=np.float64),
            np.asarray(scale, dtype=np.float64),
            np.zeros((0, 0)) if skip is None else np.ascontiguousarray(skip, dtype=np.float64),
            np.zeros(0) if transform_scales is None else np.asarray(transform_scales, dtype=np.float64),
        )

    @property
    def enabled(self) -> bool:
        return self.shapes.shape[0] > 0

    @property
    def code_size(self) -> int:
        return int(self.shapes[-1, 0]) if self.enabled else 0

    def record(self) -> EncoderRecord:
        return EncoderRecord(self.weights, self.biases, self.shapes, self.activation, self.input_mean, self.input_scale,
                             self.skip, self.transform_scales)

    def encode(self, states: np.ndarray) -> np.ndarray:
        """Codes of a batch of full states (N, 4) -> (N, code_size), as the learner computes them."""
        states = np.atleast_2d(np.asarray(states, dtype=np.float64))
        out = np.empty((states.shape[0], self.code_size))
        record = self.record()  # built once: each build copies every layer
        for i in range(states.shape[0]):
            encode_state(states[i], record, out[i])
        return out


@kernel
def _activate(value: float, activation: int) -> float:
    if activation == 1:
        return 1.0 / (1.0 + math.exp(-value))
    if activation == 2:
        return math.tanh(value)
    if activation == 3:
        return max(value, 0.0)
    if activation == 4:
        return value if value > 0.0 else math.expm1(value)
    return value


class EncoderWork(NamedTuple):
    """Scratch of one encoding, made once per trial (the learner's step allocates nothing)."""

    state: np.ndarray  # the state as the encoder takes it (alpha wrapped)
    current: np.ndarray
    following: np.ndarray
    standardised: np.ndarray


@kernel
def encoder_work(encoder: EncoderRecord, inputs: int) -> EncoderWork:
    width = inputs
    for i in range(encoder.shapes.shape[0]):
        width = max(width, encoder.shapes[i, 0])
    return EncoderWork(np.empty(inputs), np.empty(width), np.empty(width), np.empty(inputs))


@kernel
def encode_state(state: np.ndarray, encoder: EncoderRecord, out: np.ndarray) -> None:
    """out = encoder(state): transform (if any) and standardise, then each layer act(W x + b), the last linear."""
    encode_state_into(state, encoder, out, encoder_work(encoder, state.shape[0]))


@kernel
def encode_state_into(state: np.ndarray, encoder: EncoderRecord, out: np.ndarray, work: EncoderWork) -> None:
    """`encode_state` in `work`'s scratch."""
    weights, biases, shapes, activation = encoder.weights, encoder.biases, encoder.shapes, encoder.activation
    input_mean, input_scale = encoder.input_mean, encoder.input_scale
    current = work.current
    following = work.following
    n_in = state.shape[0]
    standardised = work.standardised
    scales = encoder.transform_scales
    for j in range(n_in):
        value = asinh_scalar(state[j], scales[j]) if scales.shape[0] > 0 else state[j]
        standardised[j] = (value - input_mean[j]) / input_scale[j]
        current[j] = standardised[j]
    w_offset = 0
    b_offset = 0
    layers = shapes.shape[0]
    for layer in range(layers):
        n_out = shapes[layer, 0]
        n_in = shapes[layer, 1]
        last = layer == layers - 1
        for r in range(n_out):
            total = biases[b_offset + r]
            row = w_offset + r * n_in
            for c in range(n_in):
                total += weights[row + c] * current[c]
            following[r] = total if last else _activate(total, activation)
        w_offset += n_out * n_in
        b_offset += n_out
        current, following = following, current
    skip = encoder.skip
    for j in range(out.shape[0]):
        out[j] = current[j]
        if skip.shape[0] > 0:  # over the input's variables (n_in now holds the last layer's width)
            for c in range(standardised.shape[0]):
                out[j] += skip[j, c] * standardised[c]
