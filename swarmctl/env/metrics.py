"""Per-episode metrics of Table 3, accumulated inside the batched env (docs/metrics.md).

`EpisodeAccumulator` keeps running sums for every sub-environment; when episodes end the env
asks it for an `EpisodeRecords` of those rows and clears them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarmctl.config import TERMS

# Episode outcome codes (EpisodeRecords.outcome).
SUCCESS, LEADER_COLLISION, LEADER_OUT, TIMEOUT, WINGMEN_LATE = range(5)
OUTCOMES = ("success", "leader_collision", "leader_out_of_bounds", "timeout", "wingmen_late")

ABRUPT_TURN = np.pi / 6  # heading change per step counted by J_A (rad)


class EpisodeRecords(NamedTuple):
    """Finished episodes, one row each (k rows). Rates are fractions in [0, 1].

    env (k,) sub-environment index; outcome (k,) code into OUTCOMES; success (k,) bool;
    steps (k,) = J_T; fkr (k,) slot-based FKR; fkr_leader_distance (k,) FKR as the original
    counted it; path_length (k,) J_S in m, energy (k,) J_C in normalised action units and
    abruptness (k,) J_A in steps, each the mean over the swarm's UAVs; collisions (k,) J_CN
    UAVs that hit a zone; arrival_gap (k,) s, the largest abs(t_f,i - t_lead) when every UAV
    arrived, else NaN; wingmen_arrived, wingmen_lost (k,); return_leader (k,),
    return_wingmen (k,) mean over wingmen; terms_leader, terms_wingmen (k, len(TERMS))
    unweighted per-term sums (wingmen: mean over wingmen).
    """

    env: np.ndarray
    outcome: np.ndarray
    success: np.ndarray
    steps: np.ndarray
    fkr: np.ndarray
    fkr_leader_distance: np.ndarray
    path_length: np.ndarray
    energy: np.ndarray
    abruptness: np.ndarray
    collisions: np.ndarray
    arrival_gap: np.ndarray
    wingmen_arrived: np.ndarray
    wingmen_lost: np.ndarray
    return_leader: np.ndarray
    return_wingmen: np.ndarray
    terms_leader: np.ndarray
    terms_wingmen: np.ndarray

    @staticmethod
    def concat(records: "list[EpisodeRecords]") -> "EpisodeRecords":
        """Rows of several record batches stacked in order."""
        return EpisodeRecords(*(np.concatenate(cols) for cols in zip(*records)))

    def __len__(self) -> int:  # number of episodes, not of fields
        return int(self.env.shape[0])


class EpisodeAccumulator:
    """Running per-episode sums for n_envs sub-environments with n_uavs UAVs each."""

    def __init__(self, n_envs: int, n_uavs: int):
        self.formation = np.zeros(n_envs)
        self.near_leader = np.zeros(n_envs)
        self.path = np.zeros((n_envs, n_uavs))
        self.energy = np.zeros((n_envs, n_uavs))
        self.abrupt = np.zeros((n_envs, n_uavs))
        self.collisions = np.zeros((n_envs, n_uavs))
        self.returns = np.zeros((n_envs, n_uavs))
        self.terms = np.zeros((n_envs, n_uavs, len(TERMS)))

    def update(
        self,
        *,
        active: np.ndarray,
        step_len: np.ndarray,
        action: np.ndarray,
        turn: np.ndarray,
        hit: np.ndarray,
        in_formation: np.ndarray,
        near_leader: np.ndarray,
        reward: np.ndarray,
        terms: np.ndarray,
    ) -> None:
        """Add one step. active (n, N) flying at step start; step_len (n, N) m; action (n, N, 2)
        clipped normalised; turn (n, N) heading change rad; hit (n, N); in_formation, near_leader
        (n,) bool; reward (n, N); terms (n, N, T)."""
        self.formation += in_formation
        self.near_leader += near_leader
        self.path += np.where(active, step_len, 0.0)
        self.energy += np.where(active, np.abs(action).sum(axis=-1), 0.0)
        self.abrupt += active & (np.abs(turn) > ABRUPT_TURN)
        self.collisions += hit
        self.returns += reward
        self.terms += terms

    def records(
        self,
        idx: np.ndarray,
        *,
        outcome: np.ndarray,
        steps: np.ndarray,
        arrived: np.ndarray,
        alive: np.ndarray,
        arrive_step: np.ndarray,
        dt: float,
    ) -> EpisodeRecords:
        """Records of the sub-environments `idx` (k,), with their outcome (k,), steps (k,),
        final arrived/alive masks (k, N), arrival steps (k, N) (-1 if none) and the step dt (s)."""
        steps_f = np.maximum(steps, 1).astype(float)
        everyone = arrived.all(axis=1)
        gap = np.abs(arrive_step[:, 1:] - arrive_step[:, :1]).max(axis=1) * dt
        return EpisodeRecords(
            env=idx.astype(np.int64),
            outcome=outcome.astype(np.int8),
            success=outcome == SUCCESS,
            steps=steps.astype(np.int64),
            fkr=self.formation[idx] / steps_f,
            fkr_leader_distance=self.near_leader[idx] / steps_f,
            path_length=self.path[idx].mean(axis=1),
            energy=self.energy[idx].mean(axis=1),
            abruptness=self.abrupt[idx].mean(axis=1),
            collisions=self.collisions[idx].sum(axis=1).astype(np.int64),
            arrival_gap=np.where(everyone, gap, np.nan),
            wingmen_arrived=arrived[:, 1:].sum(axis=1).astype(np.int64),
            wingmen_lost=(~alive[:, 1:]).sum(axis=1).astype(np.int64),
            return_leader=self.returns[idx, 0].copy(),
            return_wingmen=self.returns[idx, 1:].mean(axis=1),
            terms_leader=self.terms[idx, 0].copy(),
            terms_wingmen=self.terms[idx, 1:].mean(axis=1),
        )

    def clear(self, idx: np.ndarray) -> None:
        """Zero the sums of sub-environments `idx`."""
        for arr in vars(self).values():
            arr[idx] = 0.0
