"""The SAC update against Eq. (17)-(20), written out independently on a tiny batch."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import torch

from swarmctl.config import SacConfig
from swarmctl.learner.batch import RoleBatch, ego_order, role_batch
from swarmctl.learner.replay import Replay
from swarmctl.learner.sac import SacLearner

N_UAVS, B = 2, 5


def tiny_learner(**changes) -> SacLearner:
    cfg = replace(SacConfig(hidden=(6, 5), batch_size=B), **changes)
    return SacLearner(n_uavs=N_UAVS, cfg=cfg, seed=3)


def tiny_batch(seed=0) -> RoleBatch:
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return RoleBatch(
        state=r(2, B, 20), obs=r(2, B, 10), action=torch.tanh(r(2, B, 2)), all_action=torch.tanh(r(2, B, 4)),
        reward=r(2, B), next_state=r(2, B, 20), next_obs=r(2, B, 10),
        done=(r(2, B) > 1.0).float(), weight=torch.ones(2, B),
    )


def mlp(params, member, x, norm=False):
    """Plain per-member MLP: the reference the stacked networks must match. `norm`: each hidden
    pre-activation standardised over its units (`sac.critic_norm`, the critics' default)."""
    ws, bs = params[: len(params) // 2], params[len(params) // 2 :]
    for i, (w, b) in enumerate(zip(ws, bs)):
        x = x @ w[member] + b[member, 0]
        if i < len(ws) - 1:
            if norm:
                x = (x - x.mean(-1, keepdim=True)) / torch.sqrt(x.var(-1, unbiased=False, keepdim=True) + 1e-5)
            x = torch.relu(x)
    return x


def critic(params, member, x):
    return mlp(params, member, x, norm=True)


def params_of(net):
    return [p.detach().clone() for p in list(net.weights) + list(net.biases)]


def test_update_matches_equations_17_to_20():
    learner = tiny_learner()
    batch = tiny_batch()
    qf, vf, vf_t, actor = (params_of(n) for n in (learner.qf, learner.vf, learner.vf_target, learner.actor))
    log_alpha = learner.log_alpha.detach().clone()
    gen_state = learner.gen.get_state()
    gamma = learner.cfg.gamma

    stats = learner.update(batch)

    for role in range(2):
        s, a, r, s2, d = batch.state[role], batch.action[role], batch.reward[role], batch.next_state[role], batch.done[role]
        # Eq. (17): U_q = r + gamma (1 - d) V_target(S'), loss = mean (Q_i - U_q)^2 summed over i
        u_q = r + gamma * (1 - d) * critic(vf_t, role, s2)[:, 0]
        q = [critic(qf, 2 * role + i, torch.cat([s, a], -1))[:, 0] for i in (0, 1)]
        expected_q = sum(((qi - u_q) ** 2).mean() for qi in q)
        assert math.isclose(stats.qf_loss[role], float(expected_q), rel_tol=1e-5)
        assert math.isclose(stats.q_mean[role], float(q[0].mean()), rel_tol=1e-5)
    # the actor's draw uses the learner's generator after the critic step: replay it
    g = torch.Generator()
    g.set_state(gen_state)
    out = torch.stack([mlp(actor, role, batch.obs[role]) for role in range(2)])
    mean, log_std = out[..., :2], out[..., 2:].clamp(-5, 2)
    noise = torch.randn(mean.shape, generator=g)
    u = mean + noise * log_std.exp()
    pi = torch.tanh(u)
    normal_logp = (-0.5 * noise**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_pi = normal_logp - torch.log(1 - pi**2 + 1e-12).sum(-1)  # tanh change of variables
    alpha = log_alpha.exp()
    qf_new = params_of(learner.qf)  # critics after their step (Algorithm 1 order)
    for role in range(2):
        s = batch.state[role]
        q_pi = [critic(qf_new, 2 * role + i, torch.cat([s, pi[role]], -1))[:, 0] for i in (0, 1)]
        # Eq. (18): U_v = min_i Q_i(S, A~pi) - alpha log pi
        u_v = torch.min(q_pi[0], q_pi[1]) - alpha[role] * log_pi[role]
        expected_v = ((critic(vf, role, s)[:, 0] - u_v) ** 2).mean()
        assert math.isclose(stats.vf_loss[role], float(expected_v), rel_tol=1e-4)
        # Eq. (20): L = mean(alpha log pi - Q0(S, A~pi))
        expected_actor = (alpha[role] * log_pi[role] - q_pi[0]).mean()
        assert math.isclose(stats.actor_loss[role], float(expected_actor), rel_tol=1e-4, abs_tol=1e-6)
        assert math.isclose(stats.entropy[role], float(-log_pi[role].mean()), rel_tol=1e-4)


def test_critic_step_descends_the_q_loss():
    learner = tiny_learner()
    batch = tiny_batch(1)
    before, vf_target = copy.deepcopy(learner.qf), copy.deepcopy(learner.vf_target)
    learner.update(batch)
    # recompute the Q loss gradient at the old parameters; Adam's first step is -lr * sign(g)
    x = torch.cat([batch.state, batch.action], -1).repeat_interleave(2, dim=0)
    with torch.no_grad():
        u_q = batch.reward + learner.cfg.gamma * (1 - batch.done) * vf_target(batch.next_state).squeeze(-1)
    q = before(x).reshape(2, 2, -1)
    loss = ((q - u_q[:, None]) ** 2).sum(1).mean(1).sum()
    loss.backward()
    for p_old, p_new in zip(before.parameters(), learner.qf.parameters()):
        step = (p_new.detach() - p_old.detach())
        mask = p_old.grad.abs() > 1e-6
        expected = -learner.cfg.critic_lr * torch.sign(p_old.grad)
        torch.testing.assert_close(step[mask], expected[mask], rtol=1e-2, atol=1e-6)


def test_soft_target_update():
    learner = tiny_learner(tau=0.25)
    target0 = params_of(learner.vf_target)
    learner.update(tiny_batch(2))
    vf1 = params_of(learner.vf)
    for t0, v1, t1 in zip(target0, vf1, params_of(learner.vf_target)):
        torch.testing.assert_close(t1, 0.75 * t0 + 0.25 * v1)


def test_averaged_actor_is_a_polyak_average_and_leaves_training_alone():
    plain, avg = tiny_learner(policy_avg_tau=0.0), tiny_learner(policy_avg_tau=0.25)
    actor0 = params_of(avg.actor)
    for learner in (plain, avg):
        learner.update(tiny_batch(2))
    actor1 = params_of(avg.actor)
    for a0, a1, m in zip(actor0, actor1, params_of(avg.actor_avg)):
        torch.testing.assert_close(m, 0.75 * a0 + 0.25 * a1)  # theta_bar <- 0.75 theta_bar + 0.25 theta
    for p, q in zip(params_of(plain.actor), actor1):  # the live actor trains exactly as without it
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    obs = np.random.default_rng(0).normal(size=(4, N_UAVS, 10)).astype(np.float32)
    live = avg.act(obs, deterministic=True)
    restored = tiny_learner(policy_avg_tau=0.25)
    restored.load_state_dict(avg.state_dict())  # the checkpoint carries the average
    restored.use_averaged_actor()
    flown = restored.act(obs, deterministic=True)
    assert not np.allclose(flown, live)
    avg.actor.load_state_dict(avg.actor_avg.state_dict())
    np.testing.assert_array_equal(flown, avg.act(obs, deterministic=True))
    assert plain.actor_avg is None and "actor_avg" not in plain.state_dict()


def test_alpha_moves_toward_the_target_entropy():
    # a target far above the policy's entropy raises alpha; far below lowers it
    up, down = tiny_learner(target_entropy=50.0), tiny_learner(target_entropy=-50.0)
    for _ in range(20):
        up.update(tiny_batch())
        down.update(tiny_batch())
    assert (up.log_alpha > 0).all() and (down.log_alpha < 0).all()


def test_stacked_networks_equal_separate_networks():
    learner = tiny_learner()
    x = torch.randn(2, 7, 10)
    out = learner.actor(x)
    ps = params_of(learner.actor)
    for role in range(2):
        torch.testing.assert_close(out[role], mlp(ps, role, x[role]))


def test_act_uses_leader_actor_for_uav0_and_wingman_actor_for_the_rest():
    learner = tiny_learner()
    obs = np.random.default_rng(0).standard_normal((3, 4, 10)).astype(np.float32)  # 3 wingmen: any K works
    act = learner.act(obs, deterministic=True)
    ps = params_of(learner.actor)
    t = torch.from_numpy(obs)
    np.testing.assert_allclose(act[:, 0], torch.tanh(mlp(ps, 0, t[:, 0])[:, :2]).numpy(), rtol=1e-5)
    np.testing.assert_allclose(act[:, 1:], torch.tanh(mlp(ps, 1, t[:, 1:])[..., :2]).numpy(), rtol=1e-5)
    assert act.shape == (3, 4, 2) and np.abs(learner.act(obs)).max() <= 1.0


def test_ego_order_and_role_batch():
    np.testing.assert_array_equal(ego_order(np.array([1, 2, 3]), 4), [[0, 1, 2, 3], [0, 2, 1, 3], [0, 3, 1, 2]])
    rep = Replay(capacity=50, n_uavs=3)
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((20, 3, 10)).astype(np.float32)
    valid = np.ones((20, 3), bool)
    valid[:, 2] = False  # wingman 2 lost: only wingman 1 may be chosen
    rep.add(obs, rng.uniform(-1, 1, (20, 3, 2)), rng.standard_normal((20, 3)), obs + 1, np.zeros((20, 3), bool), np.zeros(20, bool), valid)
    b = role_batch(rep.sample(16, rng), rng)
    assert b.state.shape == (2, 16, 30) and b.obs.shape == (2, 16, 10) and b.all_action.shape == (2, 16, 6)
    torch.testing.assert_close(b.obs[1], b.state[1, :, 10:20])  # ego order: the chosen wingman second
    torch.testing.assert_close(b.state[0, :, :10], b.state[1, :, :10])  # the leader first in both
    assert (b.weight == 1).all()


def test_bf16_matmuls_give_close_losses_and_fp32_parameters():
    full, half = tiny_learner(), tiny_learner(bf16=True, backward="autograd")
    batch = tiny_batch(4)
    a, b = full.update(batch), half.update(batch)
    np.testing.assert_allclose(b.qf_loss, a.qf_loss, rtol=0.05)
    assert all(p.dtype == torch.float32 for p in half.qf.parameters())
    assert half.act(np.zeros((2, 3, 10), np.float32)).dtype == np.float32


def test_critic_layer_norm_normalises_hidden_layers_of_the_critics_only():
    """`sac.critic_norm` (not in the paper): each hidden pre-activation of Q and V is
    standardised over its units; the actors are unchanged."""
    from swarmctl.learner.nets import StackedMLP

    net = StackedMLP(2, (5, 8, 1), init_std=0.5, generator=torch.Generator().manual_seed(0), layer_norm=True)
    x = torch.randn(2, 7, 5)
    for member in range(2):
        torch.testing.assert_close(net(x)[member], critic(params_of(net), member, x[member]))
    normed = SacLearner(n_uavs=2, cfg=SacConfig(), seed=3)  # the default since session 8
    plain = SacLearner(n_uavs=2, cfg=replace(SacConfig(), critic_norm=False), seed=3)
    assert normed.qf.layer_norm and normed.vf.layer_norm and normed.vf_target.layer_norm and not normed.actor.layer_norm
    assert not plain.qf.layer_norm
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 2, 10)).astype(np.float32)
    np.testing.assert_array_equal(normed.act(obs, deterministic=True), plain.act(obs, deterministic=True))
