"""Algorithm 2: greedy layer-wise pretraining, unrolling, fine-tuning (thesis Section 2.2.3).

1. Pretraining: encoder layer l is trained as a shallow auto-encoder on the codes of the
   layers below it (the normalised data for l = 1).
2. Unrolling: the deep network is assembled from the pretrained encoders, its decoder
   initialised from their transposes (W3 = W2', W4 = W1') and the shallow decoders' biases.
3. Fine-tuning of the whole network.

The cost is Eq. 2.2.30: mean squared error (optionally weighted per state variable)
plus weight decay lambda/2 * sum W^2. Full-batch gradient descent can be accumulated
over chunks (`chunk_size`) so large hidden layers fit in memory without changing the step.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import torch
from torch import nn

from segctl.config import SaeConfig, SaePhase
from segctl.sae.backprop import Chain, Workspace, chain_cost_and_gradient
from segctl.sae.cost import reconstruction_cost, weight_decay_cost
from segctl.sae.model import StackedAutoencoder, activation_module
from segctl.sae.transform import asinh_forward_array

OnIteration = Callable[[dict[str, Any]], None]


def choose_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device = 'cuda' but no CUDA device is available")
    return torch.device(name)


def fit_normalisation(states: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Mean and scale for (x - mean) / scale: standardisation, or identity for 'none'."""
    if kind == "none":
        return np.zeros(states.shape[1]), np.ones(states.shape[1])
    return states.mean(axis=0), np.maximum(states.std(axis=0), 1e-12)


def _optimiser(phase: SaePhase, parameters: list[nn.Parameter]) -> torch.optim.Optimizer:
    if phase.optimiser == "sgd":
        return torch.optim.SGD(parameters, lr=phase.learning_rate)
    if phase.optimiser == "adam":
        return torch.optim.Adam(parameters, lr=phase.learning_rate)
    # one "iteration" of L-BFGS is up to 20 inner steps with a strong-Wolfe line search
    return torch.optim.LBFGS(parameters, lr=phase.learning_rate, max_iter=20, history_size=20,
                             line_search_fn="strong_wolfe")


@dataclass
class Phase:
    """One phase of Algorithm 2: a network (a shallow auto-encoder, or the whole one) to train on `inputs`.

    `chain` (the same network as `forward`, as dense layers) takes the gradient by the written-out
    backpropagation of backprop.py instead of autograd. `first_iteration` completed ones (and
    `optimiser_state`) when resuming; `save(iteration, optimiser)` every `checkpoint_every` iterations.
    """

    name: str
    forward: Callable[[torch.Tensor], torch.Tensor]
    parameters: list[nn.Parameter]
    decay_weights: list[torch.Tensor]
    inputs: torch.Tensor
    iterations: int
    settings: SaePhase
    variable_weights: torch.Tensor | None
    noise_std: float
    chain: Chain | None
    save: Callable[[int, torch.optim.Optimizer], None]
    first_iteration: int = 0
    optimiser_state: dict[str, Any] | None = None


class PhaseTraining:
    """Trains one Phase: passes over the data, each batch's cost and gradient accumulated chunk by chunk."""

    def __init__(self, phase: Phase, config: SaeConfig, generator: torch.Generator,
                 on_iteration: OnIteration | None):
        self.phase, self.config, self.generator, self.on_iteration = phase, config, generator, on_iteration
        self.optimiser = _optimiser(phase.settings, phase.parameters)
        if phase.optimiser_state:
            self.optimiser.load_state_dict(phase.optimiser_state)
        n = phase.inputs.shape[0]
        self.batch = n if config.batch_size == "full" else min(config.batch_size, n)
        self.chunk = config.chunk_size or self.batch
        self.workspace = Workspace()

    def batch_cost(self, batch_inputs: torch.Tensor) -> torch.Tensor:
        """Gradient of the batch cost, accumulated chunk by chunk; returns the cost."""
        phase, config = self.phase, self.config
        self.optimiser.zero_grad()
        total = torch.zeros((), device=batch_inputs.device)
        for start in range(0, batch_inputs.shape[0], self.chunk):
            part = batch_inputs[start : start + self.chunk]
            share = part.shape[0] / batch_inputs.shape[0]
            noisy = part
            if phase.noise_std > 0:  # denoising: reconstruct the clean input from a corrupted one
                noise = torch.randn(part.shape, generator=self.generator, dtype=part.dtype).to(part.device)
                noisy = part + phase.noise_std * noise
            if phase.chain is not None:
                total = total + chain_cost_and_gradient(phase.chain, noisy, part, phase.variable_weights, config.cost,
                                                        share, self.workspace)
                continue
            cost = reconstruction_cost(phase.forward(noisy), part, phase.variable_weights, config.cost) * share
            cost.backward()
            total = total + cost.detach()
        if config.weight_decay > 0:
            decay = weight_decay_cost(phase.decay_weights, config.weight_decay)
            decay.backward()
            total = total + decay.detach()
        return total

    def pass_over_data(self) -> float:
        """One iteration: every batch once (shuffled when batches are smaller than the data); its mean loss."""
        inputs = self.phase.inputs
        n = inputs.shape[0]
        order = torch.randperm(n, generator=self.generator).to(inputs.device) if self.batch < n else None
        loss_sum = 0.0
        for start in range(0, n, self.batch):
            batch_inputs = inputs if order is None else inputs[order[start : start + self.batch]]
            if self.phase.settings.optimiser == "lbfgs":
                loss = self.optimiser.step(partial(self.batch_cost, batch_inputs))
            else:
                loss = self.batch_cost(batch_inputs)
                self.optimiser.step()
            loss_sum += float(loss) * batch_inputs.shape[0] / n
        return loss_sum

    def run(self) -> list[float]:
        phase, losses = self.phase, []
        for iteration in range(phase.first_iteration + 1, phase.iterations + 1):
            started = time.perf_counter()
            loss = self.pass_over_data()
            if not np.isfinite(loss):
                raise FloatingPointError(f"non-finite loss in {phase.name}, iteration {iteration}")
            losses.append(loss)
            if self.on_iteration is not None:
                self.on_iteration({"phase": phase.name, "iteration": iteration, "loss": loss,
                                   "seconds": time.perf_counter() - started})
            if iteration % self.config.checkpoint_every == 0 and iteration < phase.iterations:
                phase.save(iteration, self.optimiser)
        return losses


def train_phase(phase: Phase, config: SaeConfig, generator: torch.Generator,
                on_iteration: OnIteration | None = None) -> list[float]:
    """Train `phase.parameters` to reconstruct `phase.inputs`; the loss of each iteration."""
    return PhaseTraining(phase, config, generator, on_iteration).run()


Checkpoint = dict[str, Any]
OnCheckpoint = Callable[[Checkpoint], None]


class SaeTraining:
    """Algorithm 2 on one model: the phases in order, the checkpoints between and inside them."""

    def __init__(self, states: np.ndarray, config: SaeConfig, on_iteration: OnIteration | None,
                 on_checkpoint: OnCheckpoint | None, resume: Checkpoint | None):
        torch.manual_seed(config.seed)
        self.config, self.on_iteration, self.on_checkpoint, self.resume = config, on_iteration, on_checkpoint, resume
        self.generator = torch.Generator().manual_seed(config.seed)
        self.device = choose_device(config.device)
        self.dtype = torch.float64 if config.dtype == "float64" else torch.float32
        scales = config.transform_scales if config.input_transform == "asinh" else None
        model = StackedAutoencoder(config.layers, config.activation, config.linear_path, scales).to(self.dtype)
        transformed = states if scales is None else asinh_forward_array(states, np.asarray(scales))
        mean, scale = fit_normalisation(transformed, config.normalisation)
        model.set_normalisation(mean, scale)
        if config.linear_path:  # PCA of the same standardised inputs the network sees
            model.start_at_pca(np.linalg.svd((transformed - mean) / scale, full_matrices=False)[2][: config.layers[-1]])
        self.model = model.to(self.device)
        self.inputs = model.normalise(torch.as_tensor(states, device=self.device))
        self.variable_weights = torch.as_tensor(config.variable_weights, dtype=self.dtype, device=self.device)
        self.depth = len(model.encoder_linear)
        self.manual = config.gradient == "manual" or (config.gradient == "auto" and not config.linear_path)
        self.start_phase, self.start_iteration, self.records = 0, 0, 0
        self.decoder_biases: list[torch.Tensor | None] = []
        if resume is not None:
            model.load_state_dict(resume["model"])
            self.generator.set_state(resume["generator"])
            self.start_phase, self.start_iteration = int(resume["phase"]), int(resume["iteration"])
            self.decoder_biases = [b if b.numel() else None for b in resume["decoder_biases"]]
            self.records = int(resume["records"])

    def counted(self, record: dict[str, Any]) -> None:
        self.records += 1
        if self.on_iteration is not None:
            self.on_iteration(record)

    def checkpoint(self, phase: int, iteration: int, optimiser: torch.optim.Optimizer | None = None,
                   shallow: nn.Module | None = None) -> None:
        if self.on_checkpoint is None:
            return
        self.on_checkpoint({
            "phase": phase, "iteration": iteration, "records": self.records,
            "model": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            "shallow": {} if shallow is None else {k: v.detach().clone() for k, v in shallow.state_dict().items()},
            "optimiser": {} if optimiser is None else copy.deepcopy(optimiser.state_dict()),
            "decoder_biases": [torch.empty(0) if b is None else b for b in self.decoder_biases],
            "generator": self.generator.get_state(), "torch_rng": torch.get_rng_state(),
        })

    def train(self) -> StackedAutoencoder:
        layer_inputs = self.inputs
        for level in range(self.depth):  # 1. greedy layer-wise pretraining (Algorithm 2, lines 1-11)
            if level >= self.start_phase and self.config.pretrain.iterations[level] > 0:
                self.pretrain(level, layer_inputs)
            elif level >= self.start_phase:
                self.decoder_biases.append(None)
            layer_inputs = _next_codes(self.model.encoder_linear[level], level, self.depth, self.model, layer_inputs)
        self.unroll()
        self.finetune()
        self.model.eval()
        return self.model.cpu()

    def pretrain(self, level: int, layer_inputs: torch.Tensor) -> None:
        """Encoder layer `level` as a shallow auto-encoder on the codes of the layers below."""
        config, resume = self.config, self.resume
        encoder = self.model.encoder_linear[level]
        resuming_here = resume is not None and level == self.start_phase
        if resuming_here and self.start_iteration == 0:  # saved before this layer's decoder was drawn
            torch.set_rng_state(resume["torch_rng"])
        decoder = nn.Linear(encoder.out_features, encoder.in_features).to(device=self.device, dtype=self.dtype)
        hidden_name = config.activation if level < self.depth - 1 else "identity"  # the code layer is linear
        output_name = config.activation if level > 0 else "identity"  # so is the reconstruction of the input
        first, optimiser_state = 0, None
        if resuming_here and self.start_iteration > 0:  # saved mid-layer: restore the decoder and optimiser
            torch.set_rng_state(resume["torch_rng"])
            decoder.load_state_dict(resume["shallow"])
            first, optimiser_state = self.start_iteration, resume["optimiser"] or None
        shallow = nn.Sequential(encoder, activation_module(hidden_name), decoder, activation_module(output_name))
        train_phase(Phase(
            name=f"pretrain-{level + 1}", forward=shallow, parameters=[*encoder.parameters(), *decoder.parameters()],
            decay_weights=[encoder.weight, decoder.weight], inputs=layer_inputs,
            iterations=config.pretrain.iterations[level], settings=config.pretrain,
            variable_weights=self.variable_weights if level == 0 else None,
            noise_std=config.input_noise if level == 0 else 0.0,
            chain=[(encoder, hidden_name), (decoder, output_name)] if self.manual else None,
            save=lambda i, optimiser: self.checkpoint(level, i, optimiser, decoder),
            first_iteration=first, optimiser_state=optimiser_state,
        ), config, self.generator, self.counted)
        self.decoder_biases.append(decoder.bias.detach().clone())
        self.checkpoint(level + 1, 0)

    def unroll(self) -> None:
        """The decoder initialised from the transposed encoders (W3 = W2', W4 = W1') and the shallow biases."""
        encoders, decoders = self.model.encoder_linear, self.model.decoder_linear
        if self.resuming_finetune:
            torch.set_rng_state(self.resume["torch_rng"])
            return
        with torch.no_grad():
            for level in range(self.depth):
                mirror = decoders[self.depth - 1 - level]
                mirror.weight.copy_(encoders[level].weight.T)
                if self.decoder_biases[level] is not None:
                    mirror.bias.copy_(self.decoder_biases[level])

    @property
    def resuming_finetune(self) -> bool:
        return self.resume is not None and self.start_phase == self.depth and self.start_iteration > 0

    def finetune(self) -> None:
        """The whole network (Algorithm 2, lines 12-17)."""
        config, model = self.config, self.model
        encoders, decoders = model.encoder_linear, model.decoder_linear
        layer_names = [config.activation] * (self.depth - 1) + ["identity"]  # hidden layers, then the linear code / output
        resuming = self.resuming_finetune
        train_phase(Phase(
            name="finetune", forward=model.forward, parameters=list(model.parameters()),
            decay_weights=[layer.weight for layer in [*encoders, *decoders]], inputs=self.inputs,
            iterations=config.finetune.iterations, settings=config.finetune, variable_weights=self.variable_weights,
            noise_std=config.input_noise,
            chain=[*zip(encoders, layer_names), *zip(decoders, layer_names)] if self.manual else None,
            save=lambda i, optimiser: self.checkpoint(self.depth, i, optimiser),
            first_iteration=self.start_iteration if resuming else 0,
            optimiser_state=self.resume["optimiser"] if resuming and self.resume is not None else None,
        ), config, self.generator, self.counted)


def train_sae(
    states: np.ndarray,
    config: SaeConfig,
    on_iteration: OnIteration | None = None,
    on_checkpoint: OnCheckpoint | None = None,
    resume: Checkpoint | None = None,
) -> StackedAutoencoder:
    """Algorithm 2 on `states` (N, 4): pretrain layer by layer, unroll, fine-tune.

    Phases are numbered 0 .. depth-1 (pretraining of each encoder layer) and depth
    (fine-tuning). `on_checkpoint` receives, every `checkpoint_every` iterations and at
    each phase's end, everything needed to continue bit for bit; `resume` takes it back.
    """
    return SaeTraining(states, config, on_iteration, on_checkpoint, resume).train()


@torch.no_grad()
def _next_codes(encoder: nn.Linear, level: int, depth: int, model: StackedAutoencoder, x: torch.Tensor) -> torch.Tensor:
    out = encoder(x)
    return model.activation(out) if level < depth - 1 else out
