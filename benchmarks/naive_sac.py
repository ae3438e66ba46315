"""The naive per-agent SAC baseline of `benchmarks/learner.py`: how most MASAC code is written.

Every agent (the leader and EACH wingman) has its own `nn.Linear` networks (actor
D-256-256-4 with a tanh-squashed Gaussian head, twin Q (D N + 2)-256-256-1, V D N-256-256-1
and a target V, D the observation width) and its own `torch.optim.Adam` per network (and for
its log alpha); the agents are updated one after another in a Python loop with the same
losses as `SacLearner.update` (Eq. 17-20).
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from swarmctl.config import SacConfig
from swarmctl.learner.nets import actor_head, squashed_gaussian
from swarmctl.learner.replay import Replay, ReplaySample
from swarmctl.learner.sac import ACT_DIM


def mlp(sizes: tuple[int, ...], init_std: float, gen: torch.Generator) -> nn.Sequential:
    """nn.Linear + ReLU MLP, weights ~ N(0, init_std) and biases 0 as the learner's (Table 1)."""
    layers: list[nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        lin = nn.Linear(fan_in, fan_out)
        with torch.no_grad():
            lin.weight.normal_(0.0, init_std, generator=gen)
            lin.bias.zero_()
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class AgentBatch(NamedTuple):
    """One agent's tensors: state, next_state (B, D N); obs (B, D); action (B, 2); reward,
    done, weight (B,)."""

    state: torch.Tensor
    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_state: torch.Tensor
    done: torch.Tensor
    weight: torch.Tensor


def agent_batches(sample: ReplaySample) -> list[AgentBatch]:
    """Every agent's view of one replay sample (global state shared, own obs/action/reward)."""
    bsz = sample.reward.shape[0]
    state = torch.from_numpy(sample.obs.reshape(bsz, -1))
    next_state = torch.from_numpy(sample.next_obs.reshape(bsz, -1))
    done = sample.terminated.astype(np.float32)
    weight = sample.valid.astype(np.float32)
    return [
        AgentBatch(
            state=state,
            obs=torch.from_numpy(np.ascontiguousarray(sample.obs[:, i])),
            action=torch.from_numpy(np.ascontiguousarray(sample.action[:, i])),
            reward=torch.from_numpy(np.ascontiguousarray(sample.reward[:, i])),
            next_state=next_state,
            done=torch.from_numpy(np.ascontiguousarray(done[:, i])),
            weight=torch.from_numpy(np.ascontiguousarray(weight[:, i])),
        )
        for i in range(sample.reward.shape[1])
    ]


def masked_mean(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return (x * w).sum() / w.sum().clamp_min(1.0)


class NaiveAgent:
    """One agent's SAC: its own nn.Module networks and one Adam per network."""

    def __init__(self, n_uavs: int, cfg: SacConfig, gen: torch.Generator, obs_dim: int):
        self.cfg, self.gen = cfg, gen
        hidden, state_dim = tuple(cfg.hidden), obs_dim * n_uavs
        self.actor = mlp((obs_dim, *hidden, 2 * ACT_DIM), cfg.init_std, gen)
        self.q0 = mlp((state_dim + ACT_DIM, *hidden, 1), cfg.init_std, gen)
        self.q1 = mlp((state_dim + ACT_DIM, *hidden, 1), cfg.init_std, gen)
        self.v = mlp((state_dim, *hidden, 1), cfg.init_std, gen)
        self.v_target = copy.deepcopy(self.v).requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(cfg.initial_alpha), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.q0_opt = torch.optim.Adam(self.q0.parameters(), lr=cfg.critic_lr)
        self.q1_opt = torch.optim.Adam(self.q1.parameters(), lr=cfg.critic_lr)
        self.v_opt = torch.optim.Adam(self.v.parameters(), lr=cfg.critic_lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr)
        self.q_params = list(self.q0.parameters()) + list(self.q1.parameters())

    def update(self, b: AgentBatch) -> torch.Tensor:
        cfg, w = self.cfg, b.weight
        alpha = self.log_alpha.exp().detach()

        # Eq. (17): both twins against r + gamma V_target(s')
        with torch.no_grad():
            u_q = b.reward + cfg.gamma * (1.0 - b.done) * self.v_target(b.next_state).squeeze(-1)
        sa = torch.cat([b.state, b.action], dim=-1)
        q0 = self.q0(sa).squeeze(-1)
        q1 = self.q1(sa).squeeze(-1)
        qf_loss = masked_mean((q0 - u_q) ** 2, w) + masked_mean((q1 - u_q) ** 2, w)
        self.q0_opt.zero_grad(set_to_none=True)
        self.q1_opt.zero_grad(set_to_none=True)
        qf_loss.backward()
        self.q0_opt.step()
        self.q1_opt.step()

        # a ~ pi(.|s), reparameterised; critics frozen for the actor's loss
        mean, log_std = actor_head(self.actor(b.obs))
        noise = torch.randn(mean.shape, generator=self.gen)
        pi_action, log_pi = squashed_gaussian(mean, log_std, noise)
        for p in self.q_params:
            p.requires_grad_(False)
        sa_pi = torch.cat([b.state, pi_action], dim=-1)
        q0_pi = self.q0(sa_pi).squeeze(-1)
        q1_pi = self.q1(sa_pi).squeeze(-1)
        for p in self.q_params:
            p.requires_grad_(True)

        # Eq. (18): V against min_i Q_i(s, a) - alpha log pi
        u_v = (torch.min(q0_pi, q1_pi) - alpha * log_pi).detach()
        vf_loss = masked_mean((self.v(b.state).squeeze(-1) - u_v) ** 2, w)
        self.v_opt.zero_grad(set_to_none=True)
        vf_loss.backward()
        self.v_opt.step()

        # Eq. (20): actor
        actor_loss = masked_mean(alpha * log_pi - q0_pi, w)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()

        # automatic entropy tuning
        alpha_loss = masked_mean(-self.log_alpha * (log_pi.detach() + cfg.target_entropy), w)
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()

        # Eq. (19): soft update of the target V
        with torch.no_grad():
            for target, source in zip(self.v_target.parameters(), self.v.parameters()):
                target.lerp_(source, cfg.tau)
            return torch.stack(
                [qf_loss, vf_loss, actor_loss, alpha_loss, self.log_alpha.exp(), -masked_mean(log_pi, w), masked_mean(q0, w)]
            )


class Naive:
    """One NaiveAgent per UAV of `replay` (n_uavs of them), updated one after another; `full`
    also samples a one-step batch of `batch_size` rows and builds every agent's tensors,
    `update_only` cycles through `prebuilt` batches made up front."""

    def __init__(self, *, replay: Replay, seed: int, batch_size: int, prebuilt: int):
        cfg = SacConfig()
        self.gen = torch.Generator().manual_seed(seed)
        self.agents = [NaiveAgent(replay.n_uavs, cfg, self.gen, replay.data["obs"].shape[-1]) for _ in range(replay.n_uavs)]
        self.replay, self.batch_size = replay, batch_size
        self.rng = np.random.default_rng(seed + 2)
        self.ring = [agent_batches(self.replay.sample(batch_size, self.rng)) for _ in range(prebuilt)]
        self.k = 0

    def _update(self, batches: list[AgentBatch]) -> np.ndarray:
        return torch.stack([agent.update(b) for agent, b in zip(self.agents, batches)]).numpy()

    def full(self) -> None:
        self._update(agent_batches(self.replay.sample(self.batch_size, self.rng)))

    def update_only(self) -> None:
        self._update(self.ring[self.k])
        self.k = (self.k + 1) % len(self.ring)

    def parameters(self) -> int:
        return sum(p.numel() for a in self.agents for m in (a.actor, a.q0, a.q1, a.v) for p in m.parameters()) + len(self.agents)
