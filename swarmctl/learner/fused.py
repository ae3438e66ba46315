"""SAC update with hand-written backward passes: the same step as `SacLearner.update`, no autograd.

`SacLearner._gradient_steps` (autograd) is the reference: it reads like the paper, one
equation per line. This module computes the same gradients with explicit batched matrix
products (`stack_forward` keeps what each layer's backward needs; `stack_backward` walks
it back; `mlp_forward` / `mlp_backward` do the same for a `StackedMLP`), calls Adam's fused
kernel directly (`swarmctl.learner.adam.adam_fused`) and skips the gradients nobody uses
(the critics' in the actor's loss, Q1's in it, the inputs' except the action columns). The
arithmetic is the reference's; what goes is autograd's graph bookkeeping, Adam's Python
step and some allocations: about 1.2x faster on this 2-core CPU, where the products
themselves take about half of a fused update at one thread (docs/scaling.md). The optimisers,
their state and the order of the steps are the reference's; `tests/test_fused_update.py`
checks the gradients one by one and the parameters after several updates. Selected by
`sac.backward = "fused"` (the default).

The step itself (`sac_step`) is a pure function of tensors, so `sac.backward = "compiled"`
runs the same equations through `torch.compile` (inductor's C++ kernels and C++ wrapper fuse
the element-wise work between the products; Adam is then written element-wise,
`adam_elementwise`, with its bias corrections computed once per step outside the graph,
because Adam's fused kernel cannot be traced). Its arithmetic is the same up to float rounding (not
bit for bit: inductor orders sums its own way); it compiles once per process and
configuration (`compiled_step`; about 30 s the first time on this machine, a few seconds
from inductor's on-disk cache).
"""
from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Callable, Hashable, NamedTuple

import torch

from swarmctl.learner.adam import AdamHyper, AdamState, adam_corrections, adam_elementwise, adam_fused, adam_tensors
from swarmctl.learner.batch import RoleBatch
from swarmctl.learner.nets import LOG_STD_MAX, LOG_STD_MIN, StackedMLP, squashed_gaussian

if TYPE_CHECKING:
    from swarmctl.learner.sac import SacLearner

_aten = torch.ops.aten
LN_EPS = 1e-5  # torch.nn.functional.layer_norm's default, what StackedMLP uses


class Tape(NamedTuple):
    """What `mlp_backward` needs from a forward pass of an n-layer stack.

    inputs[i] (E, B, in_i): layer i's input (x, then post-ReLU activations); pre[i], mean[i],
    rstd[i]: hidden layer i's pre-normalisation values and layer-norm statistics (None
    without layer norm); weights[i] (E, in_i, out_i): the weights used.
    """

    inputs: list[torch.Tensor]
    pre: list[torch.Tensor | None]
    mean: list[torch.Tensor | None]
    rstd: list[torch.Tensor | None]
    weights: list[torch.Tensor]


BF16_MIN = 64  # bf16=True: products whose three sizes all reach this run in bfloat16


def _bmm(a: torch.Tensor, b: torch.Tensor, bf16: bool) -> torch.Tensor:
    """a (E, M, K) @ b (E, K, N) in float32, or with bf16 and M, K, N >= BF16_MIN, from
    bfloat16-rounded operands (the product rounded to bfloat16, returned as float32)."""
    if bf16 and min(a.shape[-2], a.shape[-1], b.shape[-1]) >= BF16_MIN:
        return torch.bmm(a.bfloat16(), b.bfloat16()).float()
    return torch.bmm(a, b)


def stack_forward(
    ws: list[torch.Tensor], bs: list[torch.Tensor], x: torch.Tensor, *, layer_norm: bool, bf16: bool = False
) -> tuple[torch.Tensor, Tape]:
    """A stack's forward pass from its weights ws[i] (E, in_i, out_i) and biases bs[i]
    (E, 1, out_i): x (E, B, in) -> (E, B, out), plus the tape for `stack_backward`.
    bf16: the hidden-by-hidden products in bfloat16 (`_bmm`)."""
    tape = Tape([], [], [], [], ws)
    for i, (w, b) in enumerate(zip(ws, bs)):
        tape.inputs.append(x)
        x = _bmm(x, w, bf16).add_(b)  # x W + b
        if i < len(ws) - 1:
            mu = rstd = pre = None
            if layer_norm:
                pre = x
                x, mu, rstd = _aten.native_layer_norm(x, x.shape[-1:], None, None, LN_EPS)
            tape.pre.append(pre)
            tape.mean.append(mu)
            tape.rstd.append(rstd)
            x = torch.relu_(x)  # in place: the pre-ReLU values are not needed (the layer norm keeps its input)
    return x, tape


def stack_backward(
    tape: Tape, grad: torch.Tensor, *, layer_norm: bool, params: bool = True, input_cols: slice | None = None,
    bf16: bool = False,
) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """Backward pass of `stack_forward`: grad = dL/d out (E, B, out); bf16 as there.

    Returns the parameter gradients (weights then biases, shaped like them; empty when
    params=False) and dL/d x[..., input_cols] (E, B, len(cols)), or None when input_cols is None.
    """
    n = len(tape.weights)
    gw: list[torch.Tensor] = [None] * n  # type: ignore[list-item]
    gb: list[torch.Tensor] = [None] * n  # type: ignore[list-item]
    grad_in = None
    for i in range(n - 1, -1, -1):
        w, h = tape.weights[i], tape.inputs[i]
        if params:
            gw[i] = _bmm(h.transpose(1, 2), grad, bf16)  # dL/dW = h^T g   (E, in, out)
            gb[i] = grad.sum(1, keepdim=True)  # dL/db = sum_B g     (E, 1, out)
        if i > 0:
            grad = _bmm(grad, w.transpose(1, 2), bf16)  # dL/dh = g W^T  (E, B, in)
            grad = _aten.threshold_backward(grad, h, 0.0)  # ReLU: 0 where h <= 0
            if layer_norm:  # layer norm without gain or bias
                grad = _aten.native_layer_norm_backward(
                    grad, tape.pre[i - 1], h.shape[-1:], tape.mean[i - 1], tape.rstd[i - 1], None, None, [True, False, False]
                )[0]
        elif input_cols is not None:
            grad_in = torch.bmm(grad, w[:, input_cols].transpose(1, 2))
    return (gw + gb) if params else [], grad_in


def mlp_forward(net: StackedMLP, x: torch.Tensor, *, members: slice = slice(None)) -> tuple[torch.Tensor, Tape]:
    """`net(x)` for x (E, B, in) -> (E, B, out), plus the tape for `mlp_backward`.

    members: which of the stack's members to run (e.g. slice(0, None, 2), every role's Q0);
    x then has that many. Parameters are read, never tracked by autograd. float32 only.
    """
    ws = [w.detach()[members] for w in net.weights]
    bs = [b.detach()[members] for b in net.biases]
    return stack_forward(ws, bs, x, layer_norm=net.layer_norm)


def mlp_backward(
    net: StackedMLP, tape: Tape, grad: torch.Tensor, *, params: bool = True, input_cols: slice | None = None,
) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """`stack_backward` of `net`'s forward pass (see there)."""
    return stack_backward(tape, grad, layer_norm=net.layer_norm, params=params, input_cols=input_cols)


class Hyper(NamedTuple):
    """The step's constants: discount, per-role target entropy, critics' layer norm,
    bfloat16 hidden-by-hidden products (`sac.bf16` with the compiled step), the rates of
    the target V's and the averaged actor's soft updates."""

    gamma: float
    target_entropy: float
    layer_norm: bool
    bf16: bool
    tau: float
    avg_tau: float


class Nets(NamedTuple):
    """What one step reads and writes: the optimisers' tensors (actor, Q critics, V critic,
    alpha; `AdamState`), the target V's and the averaged actor's weights then biases (empty
    list without an averaged actor), all updated in place."""

    actor: AdamState
    qf: AdamState
    vf: AdamState
    alpha: AdamState
    vf_target: list[torch.Tensor]
    actor_avg: list[torch.Tensor]


def _members(tape: Tape, members: slice) -> Tape:
    """The part of `tape` that belongs to the stack's `members`: views, but the layer-norm
    statistics copied dense (aten's CPU `native_layer_norm_backward` reads mean and rstd as
    contiguous arrays whatever their strides: with strided views it returns wrong gradients)."""
    pick = lambda ts: [None if t is None else t[members] for t in ts]  # noqa: E731
    dense = lambda ts: [None if t is None else t[members].contiguous() for t in ts]  # noqa: E731
    return Tape(pick(tape.inputs), pick(tape.pre), dense(tape.mean), dense(tape.rstd), pick(tape.weights))


def _split(params: list[torch.Tensor], members: slice = slice(None)) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    n = len(params) // 2
    return [p.detach()[members] for p in params[:n]], [p.detach()[members] for p in params[n:]]


def sac_step(
    nets: Nets, hyper: Hyper, opt_hyper: tuple[AdamHyper, ...], b: RoleBatch, noise: torch.Tensor,
    adam: Callable[[AdamState, AdamHyper, list[torch.Tensor]], None],
) -> torch.Tensor:
    """One step of `SacLearner.update`, same equations, same order, gradients by hand.

    nets: the tensors, stepped in place; opt_hyper: the Adam constants of actor, qf, vf,
    alpha; b: the role batch (R = 2 roles, B rows, state width S = D N; `RoleBatch`); noise
    (R, B, 2): the standard normal draw of the fresh actions; adam: `adam_fused` or
    `adam_elementwise`. Returns the statistics (7, R) in `SacStats`' order (losses, alpha,
    entropy in nats, mean Q0).
    """
    h_actor, h_qf, h_vf, h_alpha = opt_hyper
    ln, bf = hyper.layer_norm, hyper.bf16
    w = b.weight
    R, B = w.shape
    count = w.sum(1).clamp_min(1.0)  # (R,)
    wm = w / count[:, None]  # (R, B): weights of the per-role masked means
    log_alpha = nets.alpha.params[0]
    alpha = log_alpha.detach().exp()  # (R,)
    S = b.state.shape[-1]

    # Eq. (17): U_q = r + gamma V_target(S'); L_q = E[(Q_i(S, A) - U_q)^2], i = 0, 1
    v_next, _ = stack_forward(*_split(nets.vf_target), b.next_state, layer_norm=ln, bf16=bf)
    gamma = hyper.gamma if b.discount is None else b.discount
    u_q = b.reward + gamma * (1.0 - b.done) * v_next.squeeze(-1)  # (R, B)
    x_q = torch.cat([b.state, b.action], dim=-1).repeat_interleave(2, dim=0)  # (2R, B, S + 2)
    q, tape = stack_forward(*_split(nets.qf.params), x_q, layer_norm=ln, bf16=bf)
    q = q.view(R, 2, B)
    td = q - u_q[:, None]
    qf_loss = (td.pow(2).sum(1) * wm).sum(1)  # (R,)
    grads, _ = stack_backward(tape, (2.0 * td * wm[:, None]).view(2 * R, B, 1), layer_norm=ln, bf16=bf)  # dL_q/dQ_i
    adam(nets.qf, h_qf, grads)

    # Fresh actions A ~ pi(.|s) with log pi, reparameterised: u = mean + std * noise, A = tanh(u)
    out, actor_tape = stack_forward(*_split(nets.actor.params), b.obs, layer_norm=False, bf16=bf)  # (R, B, 4)
    mean, raw_log_std = out.chunk(2, dim=-1)
    log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    pi_action, log_pi = squashed_gaussian(mean, log_std, noise)  # (R, B, 2), (R, B): the reference's own
    std = log_std.exp()
    # Q0 and Q1 of those actions with the critics just stepped, in one pass of the stack
    # (members 2r, 2r + 1: role r's Q0, Q1); the actor's loss goes through Q0's members only
    x_pi = torch.cat([b.state, pi_action], dim=-1).repeat_interleave(2, dim=0)  # (2R, B, S + 2)
    q_pi, q_pi_tape = stack_forward(*_split(nets.qf.params), x_pi, layer_norm=ln, bf16=bf)
    q0_pi, q1_pi = q_pi.view(R, 2, B).unbind(1)  # (R, B) each
    q0_tape = _members(q_pi_tape, slice(0, None, 2))

    # Eq. (18): U_v = min_i Q_i(S, A) - alpha log pi(A|S); L_v = E[(V(S) - U_v)^2]
    u_v = torch.min(q0_pi, q1_pi) - alpha[:, None] * log_pi
    v, v_tape = stack_forward(*_split(nets.vf.params), b.state, layer_norm=ln, bf16=bf)
    dv = v.squeeze(-1) - u_v
    vf_loss = (dv.pow(2) * wm).sum(1)
    grads, _ = stack_backward(v_tape, (2.0 * dv * wm).unsqueeze(-1), layer_norm=ln, bf16=bf)
    adam(nets.vf, h_vf, grads)

    # Eq. (20): L_pi = E[alpha log pi(A|S) - Q0(S, A)], through A into the frozen Q0 of each role
    actor_loss = ((alpha[:, None] * log_pi - q0_pi) * wm).sum(1)
    _, g_action = stack_backward(q0_tape, -wm.unsqueeze(-1), layer_norm=ln, params=False, input_cols=slice(S, None), bf16=bf)  # dL/dA
    g_logpi = (alpha[:, None] * wm).unsqueeze(-1)  # dL/dlog pi (R, B, 1)
    # d log pi / du_j = 2 tanh(u_j); dA_j/du_j = 1 - A_j^2; d log pi / d log std_j = -1 (+ via u)
    g_u = g_action * (1.0 - pi_action.pow(2)) + g_logpi * 2.0 * pi_action
    g_log_std = g_u * noise * std - g_logpi
    g_log_std = torch.where((raw_log_std >= LOG_STD_MIN) & (raw_log_std <= LOG_STD_MAX), g_log_std, 0.0)
    grads, _ = stack_backward(actor_tape, torch.cat([g_u, g_log_std], dim=-1), layer_norm=False, bf16=bf)
    adam(nets.actor, h_actor, grads)

    # Automatic entropy: L_alpha = E[-log alpha (log pi + H_target)]
    target = log_pi + hyper.target_entropy
    alpha_loss = -log_alpha.detach() * (target * wm).sum(1)
    adam(nets.alpha, h_alpha, [-(target * wm).sum(1)])  # dL_alpha / dlog alpha

    # Eq. (19): soft update of the target V, w_bar <- (1 - tau) w_bar + tau w
    torch._foreach_lerp_(nets.vf_target, nets.vf.params, hyper.tau)
    # averaged actor (not in the paper): theta_bar <- (1 - tau_pi) theta_bar + tau_pi theta
    if nets.actor_avg:
        torch._foreach_lerp_(nets.actor_avg, nets.actor.params, hyper.avg_tau)

    entropy = -(log_pi * wm).sum(1)
    q_mean = (q[:, 0] * wm).sum(1)
    return torch.stack([qf_loss, vf_loss, actor_loss, alpha_loss, log_alpha.detach().exp(), entropy, q_mean])


COMPILE_OPTIONS = {"cpp_wrapper": True}  # inductor's C++ wrapper: less per-kernel Python (about 4 % of a step)


@functools.cache
def compiled_step(key: Hashable) -> Callable[..., torch.Tensor]:
    """`sac_step` with `adam_elementwise` through `torch.compile`, one per key (the step's
    constants and shapes, `fused_update`).

    Each key's function gets a code object of its own: dynamo keeps its compiled graphs per
    code object and checks their guards in turn on every call, so one shared function would
    pay for every other configuration's guards in the same process. A key that misses
    something only costs a recompile (the guards still decide)."""

    def step(nets: Nets, hyper: Hyper, opt_hyper: tuple[AdamHyper, ...], b: RoleBatch, noise: torch.Tensor) -> torch.Tensor:
        return sac_step(nets, hyper, opt_hyper, b, noise, adam_elementwise)

    step.__code__ = step.__code__.replace(co_name=f"sac_step_{compiled_step.cache_info().currsize}")
    return torch.compile(step, fullgraph=True, dynamic=False, options=COMPILE_OPTIONS)


def fused_update(learner: SacLearner, b: RoleBatch) -> torch.Tensor:
    """One step of `SacLearner.update` by `sac_step`: learner (its networks, optimisers,
    log_alpha, generator and config) stepped in place; b the role batch. Returns the
    statistics (7, R) in `SacStats`' order. `sac.backward = "compiled"` runs it compiled."""
    cfg = learner.cfg
    opts = [adam_tensors(o) for o in (learner.actor_opt, learner.qf_opt, learner.vf_opt, learner.alpha_opt)]
    noise = torch.randn(b.action.shape, generator=learner.gen)  # the actions' noise (R, B, 2)
    hyper = Hyper(
        float(cfg.gamma), float(cfg.target_entropy), bool(cfg.critic_norm), bool(cfg.bf16), float(cfg.tau), float(cfg.policy_avg_tau)
    )
    opt_hyper = tuple(h for _, h in opts)
    averaged = [] if learner.actor_avg is None else list(learner.actor_avg.parameters())
    if cfg.backward == "compiled":
        detached = [AdamState(*([t.detach() for t in ts] for ts in s[:4]), corr=adam_corrections(s, h)) for s, h in opts]
        nets = Nets(*detached, [p.detach() for p in learner.vf_target.parameters()], [p.detach() for p in averaged])
        key = (hyper, opt_hyper, tuple(b.state.shape), tuple(b.obs.shape), b.discount is None, len(averaged))
        return compiled_step(key)(nets, hyper, opt_hyper, b, noise)
    nets = Nets(*(s for s, _ in opts), list(learner.vf_target.parameters()), averaged)
    return sac_step(nets, hyper, opt_hyper, b, noise, adam_fused)
