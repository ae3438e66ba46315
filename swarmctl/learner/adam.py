"""Adam as plain functions of an optimiser's tensors, for the fused and compiled SAC steps.

`adam_tensors` reads a one-group fused `torch.optim.Adam`'s parameters and state (creating
the state as Adam's first step would), so the steps here update the very tensors the
optimiser owns and `opt.state_dict()` / checkpoints stay Adam's own. `adam_fused` is Adam's
own kernel without its Python bookkeeping (bit for bit `opt.step()`); `adam_elementwise` is
the same arithmetic as tensor operations, which `torch.compile` can trace.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import torch


class AdamState(NamedTuple):
    """One optimiser's tensors, in its parameters' order (updated in place): the parameters,
    their exp_avg and exp_avg_sq (shaped like them) and step counts (0-d float32). corr: for
    `adam_elementwise`, this step's bias corrections precomputed (`adam_corrections`), or None
    to compute them from the step counts inside the step."""

    params: list[torch.Tensor]
    exp_avg: list[torch.Tensor]
    exp_avg_sq: list[torch.Tensor]
    step: list[torch.Tensor]
    corr: torch.Tensor | None = None


class AdamHyper(NamedTuple):
    """One optimiser's constants (its param group's lr, betas, eps and weight decay)."""

    lr: float
    beta1: float
    beta2: float
    eps: float
    weight_decay: float


def adam_tensors(opt: torch.optim.Optimizer) -> tuple[AdamState, AdamHyper]:
    """The state of a one-group fused `torch.optim.Adam`, created as Adam's first step creates
    it when it does not exist yet (zeros, step 0), so `opt.state_dict()` stays Adam's own."""
    (group,) = opt.param_groups
    if not group["fused"] or group["amsgrad"] or group["maximize"] or group["decoupled_weight_decay"]:
        raise ValueError("the fused update runs plain fused Adam only")
    params = group["params"]
    for p in params:
        if not opt.state.get(p):
            opt.state[p] = {
                "step": torch.zeros((), dtype=torch.float32),
                "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
            }
    states = [opt.state[p] for p in params]
    state = AdamState(params, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [s["step"] for s in states])
    beta1, beta2 = group["betas"]
    return state, AdamHyper(group["lr"], beta1, beta2, group["eps"], group["weight_decay"])


def adam_fused(s: AdamState, h: AdamHyper, grads: list[torch.Tensor]) -> None:
    """Adam's step with Adam's own kernel (`torch._fused_adam_`): the result of `opt.step()`.
    Parameters that require grad also get their `.grad` (what tests read)."""
    for p, g in zip(s.params, grads):
        if p.requires_grad:
            p.grad = g
    torch._foreach_add_(s.step, 1)
    torch._fused_adam_(
        s.params, grads, s.exp_avg, s.exp_avg_sq, [], s.step, amsgrad=False, lr=h.lr, beta1=h.beta1, beta2=h.beta2,
        weight_decay=h.weight_decay, eps=h.eps, maximize=False, grad_scale=None, found_inf=None,
    )


def adam_corrections(s: AdamState, h: AdamHyper) -> torch.Tensor:
    """The next step's bias corrections (2,) float32: lr / (1 - beta1^t) and sqrt(1 - beta2^t)
    for t = the step count + 1, in double precision as Adam's fused kernel computes them.

    Computed once per step outside the compiled graph: inside it, inductor inlines these
    scalars into every vector of Adam's element-wise loop (two `pow`s per 16 elements)."""
    t = float(s.step[0]) + 1.0
    return torch.tensor([h.lr / (1.0 - h.beta1**t), math.sqrt(1.0 - h.beta2**t)], dtype=torch.float32)


def adam_elementwise(s: AdamState, h: AdamHyper, grads: list[torch.Tensor]) -> None:
    """The same step as element-wise tensor arithmetic (for `torch.compile`); equal to
    `adam_fused` up to float rounding. All steps of one optimiser are equal. Uses s.corr
    (`adam_corrections`) when given."""
    torch._foreach_add_(s.step, 1)
    if s.corr is not None:
        step_size, bias2_sqrt = s.corr[0], s.corr[1]
    else:
        step = s.step[0]
        step_size = h.lr / (1.0 - h.beta1**step)  # lr / (1 - beta1^t)
        bias2_sqrt = (1.0 - h.beta2**step).sqrt()  # sqrt(1 - beta2^t)
    for p, g, m, v in zip(s.params, grads, s.exp_avg, s.exp_avg_sq):
        if h.weight_decay:
            g = g + h.weight_decay * p
        m.lerp_(g, 1.0 - h.beta1)  # m <- beta1 m + (1 - beta1) g
        v.mul_(h.beta2).addcmul_(g, g, value=1.0 - h.beta2)  # v <- beta2 v + (1 - beta2) g^2
        p.sub_(step_size * m / (v.sqrt() / bias2_sqrt + h.eps))  # p <- p - lr m_hat / (sqrt(v_hat) + eps)


def lr_scale(progress: float, final: float) -> float:
    """The learning-rate factor of a linear decay (`sac.lr_final`): 1 at progress 0 (the
    run's first episode), `final` at progress 1 (its last), progress clipped to [0, 1]."""
    return 1.0 - (1.0 - final) * min(max(progress, 0.0), 1.0)


def set_lr(opt: torch.optim.Optimizer, lr: float) -> None:
    """Set every param group's learning rate of `opt` (read by the next step)."""
    for group in opt.param_groups:
        group["lr"] = lr


def adam_step(opt: torch.optim.Optimizer) -> None:
    """`opt.step()` of a one-group fused `torch.optim.Adam` from its parameters' `.grad`,
    without its Python bookkeeping (same kernel, same state)."""
    state, hyper = adam_tensors(opt)
    adam_fused(state, hyper, [p.grad for p in state.params])
