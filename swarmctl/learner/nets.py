"""Stacked networks: E independent MLPs evaluated as one batched matmul chain.

Every role's networks (leader, wingman) and each twin critic are one member of a stack, so
an update runs all of them with `torch.baddbmm`, no Python loop over agents. A stack's
parameters are plain tensors shaped (E, in, out) and (E, 1, out); because Adam is
element-wise, one optimiser over a stack is exactly one optimiser per member.
"""

from __future__ import annotations

import math

import numpy as np

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def native_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 natively (AVX512-BF16 or AMX). Without it (e.g. an
    AVX2-only CPU) torch emulates bfloat16 products and `sac.bf16` makes an update some 20-30
    times slower instead of faster (docs/scaling.md, session 17)."""
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)


class StackedMLP(nn.Module):
    """E MLPs with ReLU hidden layers: x (E, B, in) -> (E, B, out).

    Weights ~ N(0, init_std) (Table 1), biases 0. `layer_norm` normalises every hidden
    layer's pre-activations over its units (no learned gain or bias; not in the paper).
    """

    def __init__(
        self, members: int, sizes: tuple[int, ...], *, init_std: float, generator: torch.Generator | None = None,
        compute_dtype: torch.dtype = torch.float32, layer_norm: bool = False,
    ):
        super().__init__()
        self.members = members
        self.layer_norm = layer_norm
        self.compute_dtype = compute_dtype  # bfloat16: matmuls in bf16, parameters and output in fp32
        self.sizes = tuple(sizes)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            w = torch.empty(members, fan_in, fan_out)
            w.normal_(0.0, init_std, generator=generator)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(members, 1, fan_out)))

    def forward(self, x: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        """x (E, B, in) -> (E, B, out). `params` (weights then biases) overrides the module's own,
        e.g. detached copies so that a loss does not reach these parameters."""
        n = len(self.weights)
        ws = params[:n] if params is not None else list(self.weights)
        bs = params[n:] if params is not None else list(self.biases)
        cast = self.compute_dtype != torch.float32
        if cast:
            x = x.to(self.compute_dtype)
        for i, (w, b) in enumerate(zip(ws, bs)):
            x = torch.baddbmm(b.to(x.dtype), x, w.to(x.dtype)) if cast else torch.baddbmm(b, x, w)
            if i < n - 1:
                if self.layer_norm:
                    x = nn.functional.layer_norm(x, x.shape[-1:])
                x = torch.relu(x)
        return x.float() if cast else x

    def detached(self) -> list[torch.Tensor]:
        """The parameters as detached tensors, in the order `forward(params=...)` expects."""
        return [p.detach() for p in list(self.weights) + list(self.biases)]


def squashed_gaussian(mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """tanh-squashed Gaussian sample and its log-density.

    mean, log_std (..., A); noise (..., A) standard normal, or None for the deterministic
    action tanh(mean). Returns action (..., A) in (-1, 1) and log pi (...) in nats, with the
    tanh change of variables log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)).
    """
    if noise is None:
        u = mean
    else:
        u = mean + noise * log_std.exp()
    action = torch.tanh(u)
    if noise is None:
        return action, torch.zeros(mean.shape[:-1], dtype=mean.dtype)
    log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)
    log_prob = log_prob - (2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(-1)
    return action, log_prob


def actor_head(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Split an actor stack's output (..., 2A) into mean (..., A) and clamped log_std (..., A)."""
    mean, log_std = out.chunk(2, dim=-1)
    return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


def export_weights(net: nn.Module) -> dict[str, np.ndarray]:
    """`net`'s parameters and buffers as numpy copies (picklable, zero-copy through Ray)."""
    return {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}


def import_weights(net: nn.Module, state: dict[str, np.ndarray]) -> None:
    """Load `export_weights` output into `net` (strict: names and shapes must match)."""
    net.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in state.items()})
