"""MASAC-CA's learner: one SAC per role (leader, shared wingman), stacked and updated together.

Section 4.2 and Algorithm 1 of the paper: per role twin Q critics Q0, Q1 on the global state
and the role's own action (D N + 2 inputs, D the observation width: 10 in the paper, 12 by default), a V critic and a target V on the global state,
a tanh-squashed Gaussian actor on the role's D-dim observation, automatic entropy tuning.
Every role's networks live in one `StackedMLP`, so an update has no loop over agents.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch

from swarmctl.config import SacConfig
from swarmctl.env.observations import OBS_DIM
from swarmctl.learner.adam import set_lr
from swarmctl.learner.batch import N_ROLES, RoleBatch
from swarmctl.learner.fused import fused_update
from swarmctl.learner.nets import StackedMLP, actor_head, export_weights, import_weights, squashed_gaussian

ACT_DIM = 2


@dataclass(frozen=True)
class SacStats:
    """One update's statistics, per role (index 0 leader, 1 wingman)."""

    qf_loss: np.ndarray  # (R,) Eq. (17), both twins summed
    vf_loss: np.ndarray  # (R,) Eq. (18)
    actor_loss: np.ndarray  # (R,) Eq. (20)
    alpha_loss: np.ndarray  # (R,)
    alpha: np.ndarray  # (R,) entropy coefficient after the update
    entropy: np.ndarray  # (R,) -E[log pi] of the sampled actions, nats
    q_mean: np.ndarray  # (R,) mean Q0 of the replayed actions


def _masked_mean(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Per-role weighted mean over the batch: x, w (R, B) -> (R,)."""
    return (x * w).sum(1) / w.sum(1).clamp_min(1.0)


class SacLearner:
    """Stacked SAC for the two roles of an N-UAV swarm (N = n_uavs at training time).

    Keyword-only: n_uavs (N), cfg (SacConfig), seed (initialises the networks and the
    sampling noise, on a private torch Generator), obs_dim (D values per UAV observation:
    10, the paper's, to 20, masac-ca+ on the planner layout; swarmctl.env.observations.obs_dim).
    """

    def __init__(self, *, n_uavs: int, cfg: SacConfig, seed: int = 0, obs_dim: int = OBS_DIM):
        self.cfg, self.n_uavs, self.obs_dim = cfg, n_uavs, obs_dim
        self.gen = torch.Generator().manual_seed(seed)
        hidden = tuple(cfg.hidden)
        state_dim = obs_dim * n_uavs
        # sac.bf16 with autograd: every product of the networks in bfloat16 (acting too); with the
        # compiled step only the update's hidden-by-hidden products (learner/fused.py)
        bf16_modules = cfg.bf16 and cfg.backward == "autograd"
        opts = {"init_std": cfg.init_std, "compute_dtype": torch.bfloat16 if bf16_modules else torch.float32}
        self.actor = StackedMLP(N_ROLES, (obs_dim, *hidden, 2 * ACT_DIM), generator=self.gen, **opts)
        # members 2r and 2r + 1 are role r's Q0 and Q1
        critic = opts | {"layer_norm": cfg.critic_norm}
        self.qf = StackedMLP(2 * N_ROLES, (state_dim + ACT_DIM, *hidden, 1), generator=self.gen, **critic)
        self.vf = StackedMLP(N_ROLES, (state_dim, *hidden, 1), generator=self.gen, **critic)
        self.vf_target = StackedMLP(N_ROLES, (state_dim, *hidden, 1), **critic)
        self.vf_target.load_state_dict(self.vf.state_dict())
        self.vf_target.requires_grad_(False)
        self.log_alpha = torch.full((N_ROLES,), math.log(cfg.initial_alpha), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, fused=True)
        self.qf_opt = torch.optim.Adam(self.qf.parameters(), lr=cfg.critic_lr, fused=True)
        self.vf_opt = torch.optim.Adam(self.vf.parameters(), lr=cfg.critic_lr, fused=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr, fused=True)
        # Polyak average of the actor (cfg.policy_avg_tau > 0; not in the paper): the policy that
        # evaluation and export fly (`use_averaged_actor`); rollouts keep the live actor
        self.actor_avg = copy.deepcopy(self.actor).requires_grad_(False) if cfg.policy_avg_tau > 0 else None
        self.updates = 0
        self.stats_type = SacStats  # what `update` returns

    # ------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, *, deterministic: bool = False) -> np.ndarray:
        """Actions (n, N', 2) in [-1, 1] for observations (n, N', D); any number of wingmen N' - 1.

        Column 0 of the UAV axis uses the leader actor, the rest the wingman actor.
        """
        n, n_uavs, _ = obs.shape
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)).reshape(1, n * n_uavs, self.obs_dim)
        mean, log_std = actor_head(self.actor(x.expand(N_ROLES, -1, -1)))
        noise = None if deterministic else torch.randn(mean.shape, generator=self.gen)
        action, _ = squashed_gaussian(mean, log_std, noise)  # (R, n N', 2)
        action = action.reshape(N_ROLES, n, n_uavs, ACT_DIM)
        out = action[1].clone()
        out[:, 0] = action[0, :, 0]
        return out.numpy()

    # ------------------------------------------------------------------ update

    def _q(self, state: torch.Tensor, action: torch.Tensor, params=None) -> torch.Tensor:
        """Q0 and Q1 of each role: state (R, B, D N), action (R, B, 2) -> (R, 2, B)."""
        x = torch.cat([state, action], dim=-1).repeat_interleave(2, dim=0)  # (2R, B, D N + 2)
        return self.qf(x, params).reshape(N_ROLES, 2, -1)

    def update(self, b: RoleBatch) -> SacStats:
        """One gradient step of every role's critics, value net, actor and alpha (Algorithm 1, 13-31).

        `sac.backward` picks how the gradients are computed: "autograd" (`_gradient_steps`,
        the reference, written equation by equation), "fused" (`fused.fused_update`, the
        same step with hand-written backward passes, faster; tests check they agree) or
        "compiled" (that step through torch.compile; equal up to rounding).
        """
        if self.cfg.backward in ("fused", "compiled"):
            with torch.no_grad():
                stats = fused_update(self, b)  # the soft updates below included (`fused.sac_step`)
        else:
            stats = self._gradient_steps(b)
            with torch.no_grad():
                # Eq. (19): soft update of the target V, w_bar <- (1 - tau) w_bar + tau w
                torch._foreach_lerp_(list(self.vf_target.parameters()), list(self.vf.parameters()), self.cfg.tau)
                # averaged actor (not in the paper): theta_bar <- (1 - tau_pi) theta_bar + tau_pi theta
                if self.actor_avg is not None:
                    torch._foreach_lerp_(list(self.actor_avg.parameters()), list(self.actor.parameters()), self.cfg.policy_avg_tau)
        self.updates += 1
        return SacStats(*stats.numpy())

    def _gradient_steps(self, b: RoleBatch) -> torch.Tensor:
        """Eq. (17), (18), (20) and the alpha loss with autograd, each followed by its Adam step.
        Returns the statistics (7, R) in `SacStats`' order."""
        cfg, w = self.cfg, b.weight
        alpha = self.log_alpha.exp().detach()  # (R,)

        # Eq. (17): U_q = r + gamma V_target(S'); L = E[(Q_i(S, A) - U_q)^2], i = 0, 1
        # (n-step samples: r is the discounted m-step sum and gamma becomes gamma^m, b.discount)
        with torch.no_grad():
            v_next = self.vf_target(b.next_state).squeeze(-1)  # (R, B)
            gamma = cfg.gamma if b.discount is None else b.discount
            u_q = b.reward + gamma * (1.0 - b.done) * v_next
        q = self._q(b.state, b.action)  # (R, 2, B)
        qf_loss = _masked_mean(((q - u_q[:, None]) ** 2).sum(1), w)  # (R,)
        self.qf_opt.zero_grad(set_to_none=True)
        qf_loss.sum().backward()
        self.qf_opt.step()

        # Fresh actions A ~ pi(.|s) with log pi, reparameterised (Eq. 18 and 20 use the same draw).
        mean, log_std = actor_head(self.actor(b.obs))
        noise = torch.randn(mean.shape, generator=self.gen)
        pi_action, log_pi = squashed_gaussian(mean, log_std, noise)  # (R, B, 2), (R, B)
        q_pi = self._q(b.state, pi_action, self.qf.detached())  # critics frozen for the actor's loss

        # Eq. (18): U_v = E[min_i Q_i(S, A) - alpha log pi(A|S)]; L = E[(V(S) - U_v)^2]
        u_v = (torch.min(q_pi[:, 0], q_pi[:, 1]) - alpha[:, None] * log_pi).detach()
        v = self.vf(b.state).squeeze(-1)
        vf_loss = _masked_mean((v - u_v) ** 2, w)
        self.vf_opt.zero_grad(set_to_none=True)
        vf_loss.sum().backward()
        self.vf_opt.step()

        # Eq. (20): L_pi = E[alpha log pi(A|S) - Q0(S, A)]
        actor_loss = _masked_mean(alpha[:, None] * log_pi - q_pi[:, 0], w)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.sum().backward()
        self.actor_opt.step()

        # Automatic entropy: L_alpha = E[-log alpha (log pi + H_target)]
        alpha_loss = _masked_mean(-self.log_alpha[:, None] * (log_pi.detach() + cfg.target_entropy), w)
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.sum().backward()
        self.alpha_opt.step()

        with torch.no_grad():
            return torch.stack(
                [qf_loss, vf_loss, actor_loss, alpha_loss, self.log_alpha.exp(), -_masked_mean(log_pi, w), _masked_mean(q[:, 0], w)]
            )

    def set_lr_scale(self, scale: float) -> None:
        """Actor and critic learning rates become Table 1's times `scale` (`sac.lr_final`);
        alpha's stays. Checkpoints keep the current rates (Adam's param groups)."""
        set_lr(self.actor_opt, self.cfg.actor_lr * scale)
        set_lr(self.qf_opt, self.cfg.critic_lr * scale)
        set_lr(self.vf_opt, self.cfg.critic_lr * scale)

    # ------------------------------------------------------------------ state

    def state_dict(self) -> dict[str, torch.Tensor | dict]:
        """Everything needed to continue training identically (networks, optimisers, alpha, RNG)."""
        return {
            "actor": self.actor.state_dict(),
            "qf": self.qf.state_dict(),
            "vf": self.vf.state_dict(),
            "vf_target": self.vf_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "qf_opt": self.qf_opt.state_dict(),
            "vf_opt": self.vf_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "gen": self.gen.get_state(),
            "updates": torch.tensor(self.updates),
        } | ({"actor_avg": self.actor_avg.state_dict()} if self.actor_avg is not None else {})

    def policy_state(self, *, averaged: bool = False) -> dict[str, np.ndarray]:
        """The actors' weights as numpy arrays: what rollout workers need to act (a broadcast).
        averaged: the Polyak-averaged actor instead, where there is one (the evaluated policy)."""
        return export_weights(self.actor_avg if averaged and self.actor_avg is not None else self.actor)

    def use_averaged_actor(self) -> None:
        """For evaluation and export: the actor becomes the Polyak-averaged one (a no-op when
        `policy_avg_tau` is 0). Training must not continue from this learner."""
        if self.actor_avg is not None:
            self.actor.load_state_dict(self.actor_avg.state_dict())

    def load_policy_state(self, state: dict[str, np.ndarray]) -> None:
        """Load `policy_state()` output into the actors (critics and optimisers untouched)."""
        import_weights(self.actor, state)

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()` output (strict: shapes must match)."""
        self.actor.load_state_dict(state["actor"])
        if self.actor_avg is not None:
            self.actor_avg.load_state_dict(state["actor_avg"])
        self.qf.load_state_dict(state["qf"])
        self.vf.load_state_dict(state["vf"])
        self.vf_target.load_state_dict(state["vf_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.qf_opt.load_state_dict(state["qf_opt"])
        self.vf_opt.load_state_dict(state["vf_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.gen.set_state(state["gen"])
        self.updates = int(state["updates"])
