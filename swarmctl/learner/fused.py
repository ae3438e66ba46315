"""SAC update with hand-written backward passes: the same step as `SacLearner.update`, no autograd.

`SacLearner._gradient_steps` (autograd) is the reference: it reads like the paper, one
equation per line. This module computes the same gradients with explicit batched matrix
products (`mlp_forward` keeps what each layer's backward needs; `mlp_backward` walks it
back), calls Adam's fused kernel directly (`adam_step`) and skips the gradients nobody uses
(the critics' in the actor's loss, Q1's in it, the inputs' except the action columns). The
arithmetic is the reference's; what goes is autograd's graph bookkeeping, Adam's Python
step and some allocations: about 1.2x faster on this 2-core CPU, where the products
themselves take about half of a fused update at one thread (docs/scaling.md). The optimisers,
their state and the order of the steps are the reference's; `tests/test_fused_update.py`
checks the gradients one by one and the parameters after several updates. Selected by
`sac.backward = "fused"` (the default).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import torch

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


def mlp_forward(net: StackedMLP, x: torch.Tensor, *, members: slice = slice(None)) -> tuple[torch.Tensor, Tape]:
    """`net(x)` for x (E, B, in) -> (E, B, out), plus the tape for `mlp_backward`.

    members: which of the stack's members to run (e.g. slice(0, None, 2), every role's Q0);
    x then has that many. Parameters are read, never tracked by autograd. float32 only.
    """
    ws = [w.detach()[members] for w in net.weights]
    bs = [b.detach()[members] for b in net.biases]
    tape = Tape([], [], [], [], ws)
    for i, (w, b) in enumerate(zip(ws, bs)):
        tape.inputs.append(x)
        x = torch.bmm(x, w).add_(b)  # x W + b
        if i < len(ws) - 1:
            mu = rstd = pre = None
            if net.layer_norm:
                pre = x
                x, mu, rstd = _aten.native_layer_norm(x, x.shape[-1:], None, None, LN_EPS)
            tape.pre.append(pre)
            tape.mean.append(mu)
            tape.rstd.append(rstd)
            x = torch.relu_(x)  # in place: the pre-ReLU values are not needed (the layer norm keeps its input)
    return x, tape


def mlp_backward(
    net: StackedMLP, tape: Tape, grad: torch.Tensor, *, params: bool = True, input_cols: slice | None = None,
) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """Backward pass of `mlp_forward`: grad = dL/d out (E, B, out).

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
            gw[i] = torch.bmm(h.transpose(1, 2), grad)  # dL/dW = h^T g   (E, in, out)
            gb[i] = grad.sum(1, keepdim=True)  # dL/db = sum_B g     (E, 1, out)
        if i > 0:
            grad = torch.bmm(grad, w.transpose(1, 2))  # dL/dh = g W^T  (E, B, in)
            grad = _aten.threshold_backward(grad, h, 0.0)  # ReLU: 0 where h <= 0
            if net.layer_norm:  # layer norm without gain or bias
                grad = _aten.native_layer_norm_backward(
                    grad, tape.pre[i - 1], h.shape[-1:], tape.mean[i - 1], tape.rstd[i - 1], None, None, [True, False, False]
                )[0]
        elif input_cols is not None:
            grad_in = torch.bmm(grad, w[:, input_cols].transpose(1, 2))
    return (gw + gb) if params else [], grad_in


def _set_grads(net: StackedMLP, grads: list[torch.Tensor]) -> None:
    for p, g in zip(list(net.weights) + list(net.biases), grads):
        p.grad = g


def adam_step(opt: torch.optim.Optimizer) -> None:
    """`opt.step()` of a one-group fused `torch.optim.Adam`, without its Python bookkeeping.

    Runs the kernel Adam's own step runs (`torch._fused_adam_`) on the optimiser's own state
    tensors, so the result and the optimiser's `state_dict` are the same. The first step,
    which creates that state, is Adam's own.
    """
    (group,) = opt.param_groups
    if not group["fused"] or group["amsgrad"] or group["maximize"] or group["decoupled_weight_decay"]:
        raise ValueError("adam_step runs plain fused Adam only")
    params = group["params"]
    if len(opt.state) < len(params):
        opt.step()
        return
    states = [opt.state[p] for p in params]
    steps = [s["step"] for s in states]
    torch._foreach_add_(steps, 1)
    beta1, beta2 = group["betas"]
    torch._fused_adam_(
        params, [p.grad for p in params], [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [], steps,
        amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
        maximize=False, grad_scale=None, found_inf=None,
    )


def fused_update(learner: SacLearner, b: RoleBatch) -> torch.Tensor:
    """One step of `SacLearner.update`, same equations, same order, gradients by hand.

    learner: a SacLearner (its networks, optimisers, log_alpha, generator and config), stepped
    in place; b: the role batch (R = 2 roles, B rows, state width S = D N; `RoleBatch`).
    Returns the statistics (7, R) in `SacStats`' order (losses, alpha, entropy in nats, mean Q0).
    The soft target update (Eq. 19) is the caller's, as for the reference.
    """
    cfg, w = learner.cfg, b.weight
    R, B = w.shape
    count = w.sum(1).clamp_min(1.0)  # (R,)
    wm = w / count[:, None]  # (R, B): weights of the per-role masked means
    alpha = learner.log_alpha.detach().exp()  # (R,)
    S = b.state.shape[-1]

    # Eq. (17): U_q = r + gamma V_target(S'); L_q = E[(Q_i(S, A) - U_q)^2], i = 0, 1
    v_next, _ = mlp_forward(learner.vf_target, b.next_state)
    gamma = cfg.gamma if b.discount is None else b.discount
    u_q = b.reward + gamma * (1.0 - b.done) * v_next.squeeze(-1)  # (R, B)
    x_q = torch.cat([b.state, b.action], dim=-1).repeat_interleave(2, dim=0)  # (2R, B, S + 2)
    q, tape = mlp_forward(learner.qf, x_q)
    q = q.view(R, 2, B)
    td = q - u_q[:, None]
    qf_loss = (td.pow(2).sum(1) * wm).sum(1)  # (R,)
    grads, _ = mlp_backward(learner.qf, tape, (2.0 * td * wm[:, None]).view(2 * R, B, 1))  # dL_q/dQ_i
    _set_grads(learner.qf, grads)
    adam_step(learner.qf_opt)

    # Fresh actions A ~ pi(.|s) with log pi, reparameterised: u = mean + std * noise, A = tanh(u)
    out, actor_tape = mlp_forward(learner.actor, b.obs)  # (R, B, 4)
    mean, raw_log_std = out.chunk(2, dim=-1)
    log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    noise = torch.randn(mean.shape, generator=learner.gen)
    pi_action, log_pi = squashed_gaussian(mean, log_std, noise)  # (R, B, 2), (R, B): the reference's own
    std = log_std.exp()
    # Q0 and Q1 of those actions with the critics just stepped (Q0 taped: the actor's loss needs it)
    x_pi = torch.cat([b.state, pi_action], dim=-1)  # (R, B, S + 2)
    q0_pi, q0_tape = mlp_forward(learner.qf, x_pi, members=slice(0, None, 2))  # members 2r: role r's Q0
    q1_pi, _ = mlp_forward(learner.qf, x_pi, members=slice(1, None, 2))
    q0_pi, q1_pi = q0_pi.squeeze(-1), q1_pi.squeeze(-1)  # (R, B)

    # Eq. (18): U_v = min_i Q_i(S, A) - alpha log pi(A|S); L_v = E[(V(S) - U_v)^2]
    u_v = torch.min(q0_pi, q1_pi) - alpha[:, None] * log_pi
    v, v_tape = mlp_forward(learner.vf, b.state)
    dv = v.squeeze(-1) - u_v
    vf_loss = (dv.pow(2) * wm).sum(1)
    grads, _ = mlp_backward(learner.vf, v_tape, (2.0 * dv * wm).unsqueeze(-1))
    _set_grads(learner.vf, grads)
    adam_step(learner.vf_opt)

    # Eq. (20): L_pi = E[alpha log pi(A|S) - Q0(S, A)], through A into the frozen Q0 of each role
    actor_loss = ((alpha[:, None] * log_pi - q0_pi) * wm).sum(1)
    _, g_action = mlp_backward(learner.qf, q0_tape, -wm.unsqueeze(-1), params=False, input_cols=slice(S, None))  # dL/dA
    g_logpi = (alpha[:, None] * wm).unsqueeze(-1)  # dL/dlog pi (R, B, 1)
    # d log pi / du_j = 2 tanh(u_j); dA_j/du_j = 1 - A_j^2; d log pi / d log std_j = -1 (+ via u)
    g_u = g_action * (1.0 - pi_action.pow(2)) + g_logpi * 2.0 * pi_action
    g_log_std = g_u * noise * std - g_logpi
    g_log_std = torch.where((raw_log_std >= LOG_STD_MIN) & (raw_log_std <= LOG_STD_MAX), g_log_std, 0.0)
    grads, _ = mlp_backward(learner.actor, actor_tape, torch.cat([g_u, g_log_std], dim=-1))
    _set_grads(learner.actor, grads)
    adam_step(learner.actor_opt)

    # Automatic entropy: L_alpha = E[-log alpha (log pi + H_target)]
    target = log_pi + cfg.target_entropy
    alpha_loss = -learner.log_alpha.detach() * (target * wm).sum(1)
    learner.log_alpha.grad = -(target * wm).sum(1)
    adam_step(learner.alpha_opt)

    entropy = -(log_pi * wm).sum(1)
    q_mean = (q[:, 0] * wm).sum(1)
    return torch.stack([qf_loss, vf_loss, actor_loss, alpha_loss, learner.log_alpha.detach().exp(), entropy, q_mean])
