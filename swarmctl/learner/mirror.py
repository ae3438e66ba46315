"""Mirror augmentation of replay samples (`sac.mirror`, not in the paper; docs/learning.md, session 21).

With one wingman the task is symmetric under the reflection of the plane y -> H - y: the
plane, its edges, the unicycle dynamics and every reward term are unchanged when each
position's y, each heading and each turn-rate command change sign, and the wingman's
formation slot (alpha_1 = 0, straight along +x of the leader) is its own mirror image. So
every stored transition is also a valid transition of the mirrored episode, with the same
reward. `Mirror.apply` reflects a random half of each sampled batch, which doubles the
episodes the critics and actors learn from at no cost to the update.

In the observations (swarmctl.env.observations) the reflection flips the sign of: y (column 1),
heading / pi (2), the goal's and the zone's y or their body-frame "left" component (5, 7), the
wingman's view of the leader's y (9) and, with "relative-tgo2", the second zone's "left" (13);
in the actions, the turn rate (column 1). With two or more wingmen the slots (alpha_i =
(i - 1) 2 pi / N) are not a mirror-symmetric set, and masac-ca+'s "plus" layouts carry the
slots, so those configurations are refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.config import EnvConfig
from swarmctl.env.observations import obs_dim
from swarmctl.errors import ConfigError
from swarmctl.learner.replay import ReplaySample

MIRROR_LAYOUTS = ("paper", "relative", "relative-tgo", "relative-tgo2")
_FLIP_ALL = (1, 2, 5, 7)  # y, heading, goal y / left, zone y / left
_FLIP_WINGMAN = (9,)  # the leader's y as a wingman sees it (the leader's column 9 is a flag)
_FLIP_SECOND_ZONE = (13,)  # "relative-tgo2": the second zone's left


@dataclass(frozen=True)
class Mirror:
    """Sign factors of the reflection: obs (N, D) for every UAV's observation, action (2,)."""

    obs: np.ndarray
    action: np.ndarray

    @staticmethod
    def for_env(env: EnvConfig) -> "Mirror":
        """The reflection for `env`'s observation layout and swarm (N = 1 + env.wingmen).

        Raises ConfigError (key `sac.mirror`) where the task is not mirror-symmetric."""
        if env.wingmen != 1:
            raise ConfigError("sac.mirror", f"needs env.wingmen = 1 (with {env.wingmen} wingmen the formation slots are not mirror-symmetric)")
        if env.observation not in MIRROR_LAYOUTS:
            raise ConfigError("sac.mirror", f"needs one of the observations {', '.join(MIRROR_LAYOUTS)}, got {env.observation!r}")
        n, d = env.wingmen + 1, obs_dim(env.observation)
        obs = np.ones((n, d), dtype=np.float32)
        obs[:, list(_FLIP_ALL)] = -1.0
        obs[1:, list(_FLIP_WINGMAN)] = -1.0
        if env.observation == "relative-tgo2":
            obs[:, list(_FLIP_SECOND_ZONE)] = -1.0
        return Mirror(obs=obs, action=np.array([1.0, -1.0], dtype=np.float32))

    def reflect(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mirror images of observations (..., N, D) and actions (..., N, 2)."""
        return obs * self.obs, action * self.action

    def apply(self, sample: ReplaySample, rng: np.random.Generator, p: float = 0.5) -> ReplaySample:
        """`sample` (B rows) with each row reflected with probability `p` (obs, next_obs and
        action; rewards and flags are invariant)."""
        flip = rng.random(sample.reward.shape[0]) < p  # (B,)
        obs_f = np.where(flip[:, None, None], self.obs, np.float32(1.0))  # (B, N, D)
        act_f = np.where(flip[:, None, None], self.action, np.float32(1.0))  # (B, 1, 2)
        return sample._replace(obs=sample.obs * obs_f, next_obs=sample.next_obs * obs_f, action=sample.action * act_f)
