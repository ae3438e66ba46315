"""Role views of replay samples: what each role's SAC update sees, as stacked tensors.

Role 0 is the leader; role 1 the (shared) wingman networks. For the wingman role each row
picks one valid wingman k, and the global state is put in ego order
(leader, wingman k, the other wingmen), so one set of wingman networks serves any wingman.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from swarmctl.config import SacConfig
from swarmctl.learner.mirror import Mirror
from swarmctl.learner.replay import Replay, ReplaySample

N_ROLES = 2


class RoleBatch(NamedTuple):
    """Per-role tensors, R = 2 roles, B rows, N UAVs; float32.

    state, next_state (R, B, D N) global states, D values per UAV observation (ego order for
    wingmen); obs, next_obs (R, B, D) the role's own observations; action (R, B, 2) own actions; all_action (R, B, 2 N)
    every UAV's action in the same order as the state; reward (R, B); done (R, B) 1 where the
    episode ended for that UAV (not by the time limit); weight (R, B) 1 for valid rows, else 0;
    discount (R, B) what multiplies V_target(next_state), gamma^m for m-step targets
    (`sac.n_step`), or None for one-step targets (gamma).
    """

    state: torch.Tensor
    obs: torch.Tensor
    action: torch.Tensor
    all_action: torch.Tensor
    reward: torch.Tensor
    next_state: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor
    weight: torch.Tensor
    discount: torch.Tensor | None = None


def ego_order(k: np.ndarray, n_uavs: int) -> np.ndarray:
    """(B, N) UAV index order putting the leader first and wingman k[b] second (the other
    wingmen follow in their own order)."""
    order = np.empty((k.shape[0], n_uavs), dtype=np.int64)
    order[:, 0] = 0
    order[:, 1] = k
    others = np.arange(1, n_uavs - 1)
    order[:, 2:] = others + (others >= k[:, None])  # wingmen 1..N-1 without k
    return order


def _stack(leader: np.ndarray, wing: np.ndarray) -> torch.Tensor:
    """(2, ...) float32 tensor of the two roles' arrays (one copy each, no np.stack)."""
    out = np.empty((2,) + leader.shape, dtype=np.float32)
    out[0], out[1] = leader, wing
    return torch.from_numpy(out)


def role_batch(sample: ReplaySample, rng: np.random.Generator, discount: np.ndarray | None = None) -> RoleBatch:
    """Stack the leader's and one random valid wingman's view of each sampled transition.
    discount: (B,) per-row bootstrap discount of n-step samples (`Replay.sample_n_step`)."""
    bsz, n_uavs = sample.reward.shape
    valid_w = sample.valid[:, 1:]
    # choose a wingman per row, uniformly among the valid ones (any if none is valid)
    scores = rng.random(valid_w.shape) + valid_w
    k = 1 + np.argmax(scores, axis=1)
    rows = np.arange(bsz)
    ego = (rows[:, None], ego_order(k, n_uavs))  # a[ego]: (B, N, ...) in ego order
    done_rows = sample.terminated  # the env never marks a time-limit truncation as terminated
    return RoleBatch(
        state=_stack(sample.obs.reshape(bsz, -1), sample.obs[ego].reshape(bsz, -1)),
        obs=_stack(sample.obs[:, 0], sample.obs[rows, k]),
        action=_stack(sample.action[:, 0], sample.action[rows, k]),
        all_action=_stack(sample.action.reshape(bsz, -1), sample.action[ego].reshape(bsz, -1)),
        reward=_stack(sample.reward[:, 0], sample.reward[rows, k]),
        next_state=_stack(sample.next_obs.reshape(bsz, -1), sample.next_obs[ego].reshape(bsz, -1)),
        next_obs=_stack(sample.next_obs[:, 0], sample.next_obs[rows, k]),
        done=_stack(done_rows[:, 0], done_rows[rows, k]),
        weight=_stack(sample.valid[:, 0], sample.valid[rows, k]),
        discount=None if discount is None else _stack(discount, discount),
    )


def sample_batch(replay: Replay, cfg: SacConfig, rng: np.random.Generator, *, window: int = 1,
                 mirror: Mirror | None = None) -> RoleBatch:
    """The role batch of one update: `cfg.batch_size` replay rows as `cfg.n_step`-step
    transitions (one-step ones, discount None, when it is 1). window: streams interleaved in
    the replay (`Replay.sample_n_step`); mirror: reflect a random half of the rows
    (`sac.mirror`, swarmctl.learner.mirror)."""
    if cfg.n_step == 1:
        sample, discount = replay.sample(cfg.batch_size, rng), None
    else:
        sample, discount = replay.sample_n_step(cfg.batch_size, rng, n=cfg.n_step, gamma=cfg.gamma, window=window)
    if mirror is not None:
        sample = mirror.apply(sample, rng)
    return role_batch(sample, rng, discount)
