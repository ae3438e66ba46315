"""The fused update (hand-written backward passes, `sac.backward = "fused"`, the default)
against the autograd reference (`sac.backward = "autograd"`): same gradients, same steps."""

from __future__ import annotations

import copy
import tomllib
from dataclasses import fields, replace

import numpy as np
import pytest
import torch

from swarmctl.config import Config, ConfigError, SacConfig
from swarmctl.configfile import config_from_dict, to_toml
from swarmctl.learner.batch import RoleBatch
from swarmctl.learner.adam import AdamState, adam_corrections, adam_elementwise, adam_fused, adam_step, adam_tensors
from swarmctl.learner.fused import _bmm, _members, mlp_backward, mlp_forward, stack_backward, stack_forward
from swarmctl.learner.nets import StackedMLP
from swarmctl.learner.sac import SacLearner, SacStats
from tests.helpers import D

N_UAVS, B = 3, 64
STATS = [f.name for f in fields(SacStats)]


def batch(seed: int, *, n_step: bool = True) -> RoleBatch:
    """A role batch with padded rows (weight 0), terminal rows and m-step discounts."""
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    s = D * N_UAVS
    return RoleBatch(
        state=r(2, B, s), obs=r(2, B, D), action=torch.tanh(r(2, B, 2)), all_action=torch.tanh(r(2, B, 2 * N_UAVS)),
        reward=r(2, B), next_state=r(2, B, s), next_obs=r(2, B, D), done=(r(2, B) > 1.0).float(),
        weight=(r(2, B) > -1.0).float(), discount=torch.full((2, B), 0.9**3) * (r(2, B) > -1.5) if n_step else None,
    )


def pair(**changes) -> tuple[SacLearner, SacLearner]:
    cfg = replace(SacConfig(hidden=(32, 24)), **changes)
    ref = SacLearner(n_uavs=N_UAVS, cfg=replace(cfg, backward="autograd"), seed=5, obs_dim=D)
    fused = SacLearner(n_uavs=N_UAVS, cfg=replace(cfg, backward="fused"), seed=5, obs_dim=D)
    return ref, fused


def grads(learner: SacLearner) -> list[torch.Tensor]:
    nets = (learner.actor, learner.qf, learner.vf)
    return [p.grad for net in nets for p in net.parameters()] + [learner.log_alpha.grad]


@pytest.mark.parametrize("critic_norm", [True, False])
def test_one_fused_update_has_the_autograd_gradients_and_statistics(critic_norm):
    """Adam hides a wrong gradient scale on its first step, so the gradients themselves are compared."""
    ref, fused = pair(critic_norm=critic_norm)
    with torch.no_grad():  # some raw log-stds beyond the clamp, where no gradient may flow
        ref.actor.biases[-1][:, :, 2:] += torch.tensor([6.0, -9.0])
        fused.actor.biases[-1][:, :, 2:] += torch.tensor([6.0, -9.0])
    b = batch(0)
    a, f = ref.update(b), fused.update(b)
    for name in STATS:
        np.testing.assert_allclose(getattr(f, name), getattr(a, name), rtol=1e-5, atol=1e-6, err_msg=name)
    for ga, gf in zip(grads(ref), grads(fused), strict=True):
        assert gf is not None and gf.shape == ga.shape
        torch.testing.assert_close(gf, ga, rtol=1e-4, atol=1e-6)
    assert grads(fused)[0].abs().sum() > 0  # the actor did receive a gradient


def test_fused_and_autograd_learners_stay_together_over_updates():
    ref, fused = pair()
    for k in range(6):
        b = batch(k, n_step=k % 2 == 0)  # one-step and m-step samples
        ref.update(b), fused.update(b)
    for name in ("actor", "qf", "vf", "vf_target", "actor_avg"):
        for pa, pf in zip(getattr(ref, name).parameters(), getattr(fused, name).parameters(), strict=True):
            torch.testing.assert_close(pf, pa, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(fused.log_alpha, ref.log_alpha)
    assert fused.updates == ref.updates == 6
    # the generators drew the same noise, so both act alike
    obs = np.random.default_rng(0).uniform(-1, 1, (3, N_UAVS, D)).astype(np.float32)
    np.testing.assert_allclose(fused.act(obs), ref.act(obs), atol=1e-4)


def test_the_fused_update_is_deterministic_and_resumes_from_a_state_dict():
    _, one = pair()
    _, two = pair()
    for k in range(3):
        one.update(batch(k))
    two.load_state_dict(copy.deepcopy(one.state_dict()))  # as a checkpoint file: no tensor shared with `one`
    a, b = one.update(batch(9)), two.update(batch(9))
    for name in STATS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for pa, pb in zip(one.qf.parameters(), two.qf.parameters()):
        assert torch.equal(pa, pb)


@pytest.mark.parametrize("layer_norm", [True, False])
def test_mlp_backward_matches_autograd_including_a_slice_of_members_and_input_columns(layer_norm):
    net = StackedMLP(4, (7, 16, 9, 3), init_std=0.3, generator=torch.Generator().manual_seed(1), layer_norm=layer_norm)
    members = slice(1, None, 2)
    x = torch.randn(2, 10, 7, requires_grad=True)
    g_out = torch.randn(2, 10, 3)
    params = [p[members] for p in list(net.weights) + list(net.biases)]
    out_ref = net(x, params)
    out_ref.backward(g_out)
    out, tape = mlp_forward(net, x.detach(), members=members)
    torch.testing.assert_close(out, out_ref.detach())
    got, g_x = mlp_backward(net, tape, g_out, input_cols=slice(5, None))
    for p, g in zip(list(net.weights) + list(net.biases), got, strict=True):
        expected = p.grad[members]
        torch.testing.assert_close(g, expected, rtol=1e-5, atol=1e-6)
        assert p.grad[0].abs().sum() == 0  # members outside the slice got nothing
    torch.testing.assert_close(g_x, x.grad[..., 5:], rtol=1e-5, atol=1e-6)


def test_adam_step_is_adams_own_step():
    torch.manual_seed(0)
    ps = [torch.nn.Parameter(torch.randn(3, 4)), torch.nn.Parameter(torch.randn(5))]
    qs = [torch.nn.Parameter(p.detach().clone()) for p in ps]
    opt_p, opt_q = (torch.optim.Adam(v, lr=1e-2, fused=True) for v in (ps, qs))
    for step in range(4):
        g = [torch.randn_like(p) for p in ps]
        for p, q, gi in zip(ps, qs, g):
            p.grad, q.grad = gi.clone(), gi.clone()
        opt_p.step()
        adam_step(opt_q)
        for p, q in zip(ps, qs):
            assert torch.equal(p, q), step
    sp, sq = opt_p.state_dict(), opt_q.state_dict()
    for k in sp["state"]:
        for name in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(sp["state"][k][name], sq["state"][k][name])


def test_adam_elementwise_with_precomputed_corrections_is_adams_step():
    """The compiled step's Adam: element-wise, with this step's bias corrections computed once
    outside the graph (`adam_corrections`), or inside it from the step counts."""
    torch.manual_seed(1)
    ps = [torch.nn.Parameter(torch.randn(3, 4)), torch.nn.Parameter(torch.randn(5))]
    opts = [torch.optim.Adam([torch.nn.Parameter(p.detach().clone()) for p in ps], lr=3e-3, fused=True) for _ in range(3)]
    for step in range(5):
        g = [torch.randn_like(p) for p in ps]
        (s0, h), (s1, _), (s2, _) = (adam_tensors(o) for o in opts)
        corr = adam_corrections(s1, h)
        assert float(corr[0]) == pytest.approx(3e-3 / (1 - 0.9 ** (step + 1)), rel=1e-6)
        with torch.no_grad():
            adam_fused(s0, h, [x.clone() for x in g])
            adam_elementwise(AdamState(*s1[:4], corr=corr), h, [x.clone() for x in g])
            adam_elementwise(s2, h, [x.clone() for x in g])
        for a, b, c in zip(s0.params, s1.params, s2.params, strict=True):
            torch.testing.assert_close(b, a, rtol=1e-6, atol=1e-7)
            torch.testing.assert_close(c, a, rtol=1e-6, atol=1e-7)
        assert float(s1.step[0]) == float(s0.step[0]) == step + 1


@pytest.mark.parametrize("layer_norm", [True, False])
def test_a_tape_restricted_to_some_members_backpropagates_as_their_own_pass(layer_norm):
    """The update evaluates Q0 and Q1 of the fresh actions in one pass of the critic stack and
    sends the actor's gradient through Q0's members of that tape (`fused._members`); it must
    equal a pass of those members alone, bit for bit. (aten's CPU layer-norm backward ignores
    the strides of its mean / rstd arguments: strided views there gave wrong gradients.)"""
    net = StackedMLP(4, (9, 16, 16, 1), init_std=0.3, generator=torch.Generator().manual_seed(4), layer_norm=layer_norm)
    x = torch.randn(2, 32, 9).repeat_interleave(2, dim=0)  # members 2r, 2r + 1 see the same rows
    g_out = torch.randn(2, 32, 1)
    even = slice(0, None, 2)
    _, tape = mlp_forward(net, x)
    _, g_x = mlp_backward(net, _members(tape, even), g_out, params=False, input_cols=slice(7, None))
    _, tape_even = mlp_forward(net, x[even], members=even)
    _, g_x_even = mlp_backward(net, tape_even, g_out, params=False, input_cols=slice(7, None))
    assert torch.equal(g_x, g_x_even)
    ws, bs = [w.detach()[even] for w in net.weights], [b.detach()[even] for b in net.biases]
    x_leaf = x[even].clone().requires_grad_(True)  # against autograd as well
    y = x_leaf
    for i, (w, b) in enumerate(zip(ws, bs)):
        y = torch.baddbmm(b, y, w)
        if i < len(ws) - 1:
            y = torch.relu(torch.nn.functional.layer_norm(y, y.shape[-1:]) if layer_norm else y)
    y.backward(g_out)
    torch.testing.assert_close(g_x, x_leaf.grad[..., 7:], rtol=1e-5, atol=1e-6)


def test_the_compiled_update_is_the_fused_one_and_shares_its_checkpoints():
    """sac.backward = "compiled": the same step through torch.compile (element-wise Adam), equal up
    to rounding; its optimiser state is Adam's own, so either backend resumes the other's state."""
    _, fused = pair()
    comp = copy.deepcopy(fused)
    comp.cfg = replace(fused.cfg, backward="compiled")
    for k in range(4):  # the first update creates Adam's state (no optimiser step has run yet)
        a, c = fused.update(batch(k)), comp.update(batch(k))
    for name in STATS:
        np.testing.assert_allclose(getattr(c, name), getattr(a, name), rtol=1e-4, atol=1e-5, err_msg=name)
    for name in ("actor", "qf", "vf", "vf_target", "actor_avg"):
        for pf, pc in zip(getattr(fused, name).parameters(), getattr(comp, name).parameters(), strict=True):
            torch.testing.assert_close(pc, pf, rtol=1e-4, atol=1e-5)
    moved = [float((p0 - p).detach().abs().max()) for p0, p in zip(pair()[1].qf.parameters(), comp.qf.parameters())]
    assert max(moved) > 1e-3  # the compiled step did write the learner's own tensors
    sf, sc = fused.qf_opt.state_dict(), comp.qf_opt.state_dict()
    assert sf["state"].keys() == sc["state"].keys() and float(sc["state"][0]["step"]) == 4.0
    for k in sf["state"]:
        for field in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(sc["state"][k][field], sf["state"][k][field], rtol=1e-3, atol=1e-6)
    back = pair()[1]  # the compiled learner's checkpoint, resumed by the fused backend
    back.load_state_dict(copy.deepcopy(comp.state_dict()))
    np.testing.assert_allclose(back.update(batch(7)).qf_loss, comp.update(batch(7)).qf_loss, rtol=1e-4)


def test_bf16_runs_the_hidden_products_in_bfloat16_and_stays_close():
    """sac.bf16 with the compiled step: products whose sizes all reach BF16_MIN take bfloat16
    operands (checked here eagerly, through the same `stack_forward` / `stack_backward`)."""
    net = StackedMLP(2, (7, 64, 64, 3), init_std=0.2, generator=torch.Generator().manual_seed(2), layer_norm=True)
    x, g_out = torch.randn(2, 96, 7), torch.randn(2, 96, 3)
    ws, bs = [w.detach() for w in net.weights], [b.detach() for b in net.biases]
    (y32, t32), (y16, t16) = (stack_forward(ws, bs, x, layer_norm=True, bf16=flag) for flag in (False, True))
    assert not torch.equal(y16, y32)  # the 64 x 64 product did run in bfloat16
    torch.testing.assert_close(y16, y32, rtol=0.05, atol=0.02)
    # the backward pass of one tape (another forward flips ReLUs near 0, which is not rounding)
    (g32, _), (g16, _) = (stack_backward(t32, g_out, layer_norm=True, bf16=flag) for flag in (False, True))
    assert not torch.equal(g16[1], g32[1]) and g16[1].dtype == torch.float32  # dL/dW of the 64 x 64 layer
    for a, b in zip(g16, g32, strict=True):
        torch.testing.assert_close(a, b, rtol=0.05, atol=0.05 * float(b.abs().max()))
    small = [w.detach() for w in StackedMLP(2, (7, 32, 3), init_std=0.2).weights]  # below BF16_MIN: float32 as before
    assert torch.equal(_bmm(x, small[0], True), torch.bmm(x, small[0]))
    assert SacConfig(bf16=True, backward="compiled").bf16


def test_backward_config_is_checked_and_old_runs_keep_autograd():
    assert SacConfig().backward == "fused"
    with pytest.raises(ConfigError, match="backward"):
        SacConfig(backward="jax")
    with pytest.raises(ConfigError, match="bf16"):
        SacConfig(bf16=True)  # the fused update is float32 only
    assert SacConfig(bf16=True, backward="autograd").bf16
    data = tomllib.loads(to_toml(Config()))
    del data["sac"]["backward"]  # as every run saved before session 11
    assert config_from_dict(data).sac.backward == "autograd"
