"""n-step returns from the replay ring, found at sampling time (`sac.n_step`, not in the paper).

The replay stores one-step transitions in insertion order, several streams interleaved (the
sub-environments of a rollout, the fragments of several workers). The step that follows
row i of the same episode is the first of the next `window` rows whose observations equal
row i's next observations, exactly (a float32 copy of the same array). From a sampled row
the chain follows up to n - 1 such successors and stops early at the end of an episode, at
a UAV's termination, at a time-limit truncation or at the newest row. For a chain of m
transitions:

    reward     sum_{j < m} gamma^j r_{t+j}      per UAV
    next_obs   the observations after step t + m - 1 (the bootstrap state)
    terminated / truncated   those of step t + m - 1
    discount   gamma^m                          what multiplies V_target(next state)

Entropy bonuses of the intermediate steps are left out (as in most n-step SAC variants);
with n = 1 every chain has m = 1 and this is the one-step target of Eq. (17).
"""

from __future__ import annotations

import numpy as np

from swarmctl.actors.rollout import Transitions


def follow_chains(
    data: dict[str, np.ndarray], *, position: int, size: int, idx: np.ndarray, n: int, gamma: float, window: int
) -> tuple[Transitions, np.ndarray]:
    """n-step view of replay rows `idx` (B,).

    data: the replay's arrays (capacity rows each, see `Replay`); position: next row to
    write; size: rows holding data; window: streams interleaved in the ring (>= 1).
    Returns (transitions of the B rows with reward, next_obs, terminated, truncated replaced
    as above; discount (B,) float32 = gamma^m).
    """
    cap = len(data["reward"])
    reward = data["reward"][idx].astype(np.float64)
    last = idx.copy()
    steps = np.ones(len(idx), dtype=np.int64)
    alive = np.ones(len(idx), dtype=bool)
    newest = (position - 1) % cap
    ahead = (newest - idx) % cap if size == cap else newest - idx  # rows written after each sampled row
    offsets = np.arange(1, window + 1)
    for j in range(1, n):
        alive &= ~data["terminated"][last].any(axis=1) & ~data["truncated"][last]
        if not alive.any():
            break
        cand = (last[:, None] + offsets) % cap  # (B, W)
        gone = (cand - idx[:, None]) % cap  # distance from the sampled row
        avail = gone <= ahead[:, None]
        match = (data["obs"][cand] == data["next_obs"][last][:, None]).all(axis=(2, 3)) & avail
        found = match.any(axis=1) & alive
        nxt = cand[np.arange(len(idx)), np.argmax(match, axis=1)]
        reward += np.where(found[:, None], gamma**j * data["reward"][nxt], 0.0)
        last = np.where(found, nxt, last)
        steps += found
        alive = found
    sample = Transitions(
        obs=data["obs"][idx], action=data["action"][idx], reward=reward.astype(np.float32),
        next_obs=data["next_obs"][last], terminated=data["terminated"][last], truncated=data["truncated"][last],
        valid=data["valid"][idx],
    )
    return sample, (gamma**steps).astype(np.float32)
