"""MADDPG baseline (Lowe et al. 2017) for the two roles, stacked like the SAC learner.

Deterministic tanh actors on each role's D-dim observation; centralised critics on the
global state and every UAV's action (D N + 2 N inputs, D the observation width, ego order for the wingman role);
target actors and critics with soft updates. Exploration is Gaussian noise on the actions.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from swarmctl.config import SacConfig
from swarmctl.env.observations import OBS_DIM
from swarmctl.learner.adam import set_lr
from swarmctl.learner.batch import N_ROLES, RoleBatch
from swarmctl.learner.nets import StackedMLP, export_weights, import_weights

ACT_DIM = 2


@dataclass(frozen=True)
class MaddpgStats:
    """One update's statistics per role (0 leader, 1 wingman)."""

    critic_loss: np.ndarray  # (R,)
    actor_loss: np.ndarray  # (R,)
    q_mean: np.ndarray  # (R,)


def _masked_mean(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return (x * w).sum(1) / w.sum(1).clamp_min(1.0)


class MaddpgLearner:
    """Keyword-only: n_uavs (N at training time), cfg (SacConfig: lrs, tau, gamma, sizes),
    noise (std of the Gaussian exploration noise, in normalised action units), seed, obs_dim
    (D values per UAV observation)."""

    def __init__(self, *, n_uavs: int, cfg: SacConfig, noise: float = 0.1, seed: int = 0, obs_dim: int = OBS_DIM):
        self.cfg, self.n_uavs, self.noise, self.obs_dim = cfg, n_uavs, noise, obs_dim
        self.gen = torch.Generator().manual_seed(seed)
        hidden = tuple(cfg.hidden)
        self.actor = StackedMLP(N_ROLES, (obs_dim, *hidden, ACT_DIM), init_std=cfg.init_std, generator=self.gen)
        self.critic = StackedMLP(N_ROLES, (obs_dim * n_uavs + ACT_DIM * n_uavs, *hidden, 1), init_std=cfg.init_std, generator=self.gen, layer_norm=cfg.critic_norm)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, fused=True)
        self.updates = 0
        self.stats_type = MaddpgStats  # what `update` returns

    def _policy(self, net: StackedMLP, obs_all: torch.Tensor) -> torch.Tensor:
        """Actions of every UAV: obs_all (R, B, N, D) in ego order (leader first) -> (R, B, N, 2)."""
        r, b, n, _ = obs_all.shape
        both = torch.tanh(net(obs_all.reshape(1, r * b * n, self.obs_dim).expand(N_ROLES, -1, -1)))
        both = both.reshape(N_ROLES, r, b, n, ACT_DIM)
        out = both[1].clone()
        out[:, :, 0] = both[0, :, :, 0]
        return out

    @torch.no_grad()
    def act(self, obs: np.ndarray, *, deterministic: bool = False) -> np.ndarray:
        """Actions (n, N', 2) for observations (n, N', D), with Gaussian noise unless deterministic."""
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]
        action = self._policy(self.actor, x)[0]
        if not deterministic:
            action = (action + self.noise * torch.randn(action.shape, generator=self.gen)).clamp(-1.0, 1.0)
        return action.numpy()

    def update(self, b: RoleBatch) -> MaddpgStats:
        """One step of every role's critic and actor, then soft target updates."""
        cfg, w = self.cfg, b.weight
        r, bsz, _ = b.state.shape
        n = self.n_uavs
        # Critic: y = r + gamma (1 - d) Q'(s', mu'(o'_1), ..., mu'(o'_N))
        with torch.no_grad():
            next_actions = self._policy(self.actor_target, b.next_state.reshape(r, bsz, n, self.obs_dim)).reshape(r, bsz, -1)
            gamma = cfg.gamma if b.discount is None else b.discount
            y = b.reward + gamma * (1.0 - b.done) * self.critic_target(torch.cat([b.next_state, next_actions], -1)).squeeze(-1)
        q = self.critic(torch.cat([b.state, b.all_action], -1)).squeeze(-1)
        critic_loss = _masked_mean((q - y) ** 2, w)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.sum().backward()
        self.critic_opt.step()

        # Actor: maximise Q(s, a_1, ..., mu(o_own), ..., a_N) with the own action replaced
        own = torch.tanh(self.actor(b.obs))  # (R, B, 2)
        actions = b.all_action.reshape(r, bsz, n, ACT_DIM).clone()
        actions[0, :, 0] = own[0]  # the leader is UAV 0
        actions[1, :, 1] = own[1]  # in ego order the wingman is UAV 1
        q_pi = self.critic(torch.cat([b.state, actions.reshape(r, bsz, -1)], -1), self.critic.detached()).squeeze(-1)
        actor_loss = _masked_mean(-q_pi, w)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.sum().backward()
        self.actor_opt.step()

        with torch.no_grad():
            for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
                for t, s in zip(target.parameters(), net.parameters()):
                    t.lerp_(s, cfg.tau)
        self.updates += 1
        with torch.no_grad():
            return MaddpgStats(*torch.stack([critic_loss, actor_loss, _masked_mean(q, w)]).numpy())

    def set_lr_scale(self, scale: float) -> None:
        """Actor and critic learning rates become the configured ones times `scale` (`sac.lr_final`)."""
        set_lr(self.actor_opt, self.cfg.actor_lr * scale)
        set_lr(self.critic_opt, self.cfg.critic_lr * scale)

    def state_dict(self) -> dict:
        """Networks, targets, optimisers and generator state, to continue training identically."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "gen": self.gen.get_state(),
            "updates": torch.tensor(self.updates),
        }

    def policy_state(self, *, averaged: bool = False) -> dict[str, np.ndarray]:
        """The actors' weights as numpy arrays: what rollout workers need to act (a broadcast).
        averaged: ignored (MADDPG keeps no averaged actor)."""
        return export_weights(self.actor)

    def use_averaged_actor(self) -> None:
        """A no-op: MADDPG keeps no averaged actor (`sac.policy_avg_tau` is for the SAC variants)."""

    def load_policy_state(self, state: dict[str, np.ndarray]) -> None:
        """Load `policy_state()` output into the actors (critics, targets, optimisers untouched)."""
        import_weights(self.actor, state)

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()` output (strict: shapes must match)."""
        for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.gen.set_state(state["gen"])
        self.updates = int(state["updates"])
