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
from typing import Any

import numpy as np
import torch
from torch import nn

from segctl.config import SaeConfig, SaePhase
from segctl.sae.backprop import Chain, Workspace, chain_cost_and_gradient
from segctl.sae.cost import reconstruction_cost, weight_decay_cost
from segctl.sae.model import StackedAutoencoder, activation_module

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


def train_phase(
    forward: Callable[[torch.Tensor], torch.Tensor],
    parameters: list[nn.Parameter],
    decay_weights: list[torch.Tensor],
    inputs: torch.Tensor,
    iterations: int,
    phase: SaePhase,
    config: SaeConfig,
    variable_weights: torch.Tensor | None,
    name: str,
    generator: torch.Generator,
    on_iteration: OnIteration | None,
    noise_std: float = 0.0,
    first_iteration: int = 0,
    optimiser_state: dict[str, Any] | None = None,
    on_checkpoint: Callable[[int, torch.optim.Optimizer], None] | None = None,
    chain: Chain | None = None,
) -> list[float]:
    """Train `parameters` to reconstruct `inputs` for `iterations` passes over the data.

    With `chain` (the same network as `forward`, as dense layers) the gradient is taken by
    the written-out backpropagation of backprop.py instead of autograd. Starts after
    `first_iteration` completed ones (with `optimiser_state`) when resuming; calls `on_checkpoint(iteration, optimiser)` every `checkpoint_every` iterations.
    """
    optimiser = _optimiser(phase, parameters)
    if optimiser_state:
        optimiser.load_state_dict(optimiser_state)
    n = inputs.shape[0]
    batch = n if config.batch_size == "full" else min(config.batch_size, n)
    chunk = config.chunk_size or batch
    losses = []
    workspace = Workspace()

    def full_cost(batch_inputs: torch.Tensor) -> torch.Tensor:
        """Gradient of the batch cost, accumulated chunk by chunk; returns the cost."""
        optimiser.zero_grad()
        total = torch.zeros((), device=batch_inputs.device)
        for start in range(0, batch_inputs.shape[0], chunk):
            part = batch_inputs[start : start + chunk]
            share = part.shape[0] / batch_inputs.shape[0]
            noisy = part
            if noise_std > 0:  # denoising: reconstruct the clean input from a corrupted one
                noisy = part + noise_std * torch.randn(part.shape, generator=generator, dtype=part.dtype).to(part.device)
            if chain is not None:
                total = total + chain_cost_and_gradient(chain, noisy, part, variable_weights, config.cost, share, workspace)
                continue
            cost = reconstruction_cost(forward(noisy), part, variable_weights, config.cost) * share
            cost.backward()
            total = total + cost.detach()
        if config.weight_decay > 0:
            decay = weight_decay_cost(decay_weights, config.weight_decay)
            decay.backward()
            total = total + decay.detach()
        return total

    for iteration in range(first_iteration + 1, iterations + 1):
        started = time.perf_counter()
        order = torch.randperm(n, generator=generator).to(inputs.device) if batch < n else None
        loss_sum = 0.0
        for start in range(0, n, batch):
            batch_inputs = inputs if order is None else inputs[order[start : start + batch]]
            if phase.optimiser == "lbfgs":
                loss = optimiser.step(lambda: full_cost(batch_inputs))
            else:
                loss = full_cost(batch_inputs)
                optimiser.step()
            loss_sum += float(loss) * batch_inputs.shape[0] / n
        if not np.isfinite(loss_sum):
            raise FloatingPointError(f"non-finite loss in {name}, iteration {iteration}")
        losses.append(loss_sum)
        if on_iteration is not None:
            on_iteration({"phase": name, "iteration": iteration, "loss": loss_sum,
                          "seconds": time.perf_counter() - started})
        if on_checkpoint is not None and iteration % config.checkpoint_every == 0 and iteration < iterations:
            on_checkpoint(iteration, optimiser)
    return losses


Checkpoint = dict[str, Any]
OnCheckpoint = Callable[[Checkpoint], None]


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
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    device = choose_device(config.device)
    dtype = torch.float64 if config.dtype == "float64" else torch.float32
    model = StackedAutoencoder(config.layers, config.activation, config.linear_path).to(dtype)
    mean, scale = fit_normalisation(states, config.normalisation)
    model.set_normalisation(mean, scale)
    if config.linear_path:  # PCA of the same standardised inputs the network sees
        model.start_at_pca(np.linalg.svd((states - mean) / scale, full_matrices=False)[2][: config.layers[-1]])
    model = model.to(device)
    inputs = model.normalise(torch.as_tensor(states, device=device))
    variable_weights = torch.as_tensor(config.variable_weights, dtype=dtype, device=device)
    encoders, decoders = model.encoder_linear, model.decoder_linear
    depth = len(encoders)
    manual = config.gradient == "manual" or (config.gradient == "auto" and not config.linear_path)
    start_phase, start_iteration = 0, 0
    decoder_biases: list[torch.Tensor | None] = []
    if resume is not None:
        model.load_state_dict(resume["model"])
        generator.set_state(resume["generator"])
        start_phase, start_iteration = int(resume["phase"]), int(resume["iteration"])
        decoder_biases = [b if b.numel() else None for b in resume["decoder_biases"]]

    def checkpoint(phase: int, iteration: int, optimiser: torch.optim.Optimizer | None,
                   shallow: nn.Module | None, records: int) -> None:
        if on_checkpoint is None:
            return
        on_checkpoint({
            "phase": phase, "iteration": iteration, "records": records,
            "model": {k: v.detach().clone() for k, v in model.state_dict().items()},
            "shallow": {} if shallow is None else {k: v.detach().clone() for k, v in shallow.state_dict().items()},
            "optimiser": {} if optimiser is None else copy.deepcopy(optimiser.state_dict()),
            "decoder_biases": [torch.empty(0) if b is None else b for b in decoder_biases],
            "generator": generator.get_state(), "torch_rng": torch.get_rng_state(),
        })

    records = int(resume["records"]) if resume is not None else 0

    def counted(record: dict[str, Any]) -> None:
        nonlocal records
        records += 1
        if on_iteration is not None:
            on_iteration(record)

    # 1. greedy layer-wise pretraining (Algorithm 2, lines 1-11)
    layer_inputs = inputs
    for level in range(depth):
        encoder = encoders[level]
        if level < start_phase:  # done before the resume point: only its codes are needed
            layer_inputs = _next_codes(encoder, level, depth, model, layer_inputs)
            continue
        if config.pretrain.iterations[level] == 0:
            decoder_biases.append(None)
            layer_inputs = _next_codes(encoder, level, depth, model, layer_inputs)
            continue
        resuming_here = resume is not None and level == start_phase
        if resuming_here and start_iteration == 0:  # saved before this layer's decoder was drawn
            torch.set_rng_state(resume["torch_rng"])
        decoder = nn.Linear(encoder.out_features, encoder.in_features).to(device=device, dtype=dtype)
        hidden_name = config.activation if level < depth - 1 else "identity"  # the code layer is linear
        output_name = config.activation if level > 0 else "identity"  # so is the reconstruction of the input
        hidden, output = activation_module(hidden_name), activation_module(output_name)
        first, optimiser_state = 0, None
        if resuming_here and start_iteration > 0:  # saved mid-layer: restore the decoder and optimiser
            torch.set_rng_state(resume["torch_rng"])
            decoder.load_state_dict(resume["shallow"])
            first, optimiser_state = start_iteration, resume["optimiser"] or None

        def shallow(x: torch.Tensor, e: nn.Linear = encoder, d: nn.Linear = decoder,
                    h: nn.Module = hidden, o: nn.Module = output) -> torch.Tensor:
            return o(d(h(e(x))))

        train_phase(
            shallow, [*encoder.parameters(), *decoder.parameters()], [encoder.weight, decoder.weight],
            layer_inputs, config.pretrain.iterations[level], config.pretrain, config,
            variable_weights if level == 0 else None, f"pretrain-{level + 1}", generator, counted,
            config.input_noise if level == 0 else 0.0, first, optimiser_state,
            lambda i, opt, lv=level, d=decoder: checkpoint(lv, i, opt, d, records),
            [(encoder, hidden_name), (decoder, output_name)] if manual else None,
        )
        decoder_biases.append(decoder.bias.detach().clone())
        layer_inputs = _next_codes(encoder, level, depth, model, layer_inputs)
        checkpoint(level + 1, 0, None, None, records)

    # 2. unroll: decoder initialised from the transposed encoders (W3 = W2', W4 = W1')
    resuming_finetune = resume is not None and start_phase == depth and start_iteration > 0
    if not resuming_finetune:
        with torch.no_grad():
            for level in range(depth):
                mirror = decoders[depth - 1 - level]
                mirror.weight.copy_(encoders[level].weight.T)
                if decoder_biases[level] is not None:
                    mirror.bias.copy_(decoder_biases[level])
    elif resume is not None:
        torch.set_rng_state(resume["torch_rng"])

    # 3. fine-tune the whole network (lines 12-17)
    weights = [layer.weight for layer in [*encoders, *decoders]]
    layer_names = [config.activation] * (depth - 1) + ["identity"]  # hidden layers, then the linear code / output
    train_phase(
        model.forward, list(model.parameters()), weights, inputs, config.finetune.iterations,
        config.finetune, config, variable_weights, "finetune", generator, counted, config.input_noise,
        start_iteration if resuming_finetune else 0,
        resume["optimiser"] if resuming_finetune and resume is not None else None,
        lambda i, opt: checkpoint(depth, i, opt, None, records),
        [*zip(encoders, layer_names), *zip(decoders, layer_names)] if manual else None,
    )
    model.eval()
    return model.cpu()


@torch.no_grad()
def _next_codes(encoder: nn.Linear, level: int, depth: int, model: StackedAutoencoder, x: torch.Tensor) -> torch.Tensor:
    out = encoder(x)
    return model.activation(out) if level < depth - 1 else out
