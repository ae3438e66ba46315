"""Reward terms of Section 3.3 (`masac_ca`) and of the baseline MASAC (`masac`).

Each function returns the unweighted terms as an array (n_envs, n_uavs, len(TERMS)) in
`swarmctl.config.TERMS` order; the env forms each UAV's reward as the weighted sum of its
row (Eq. 15 for the leader, the wingman formula for wingmen). Terms a role does not have
(the leader's `dtgo`, a wingman's `termination`) are zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.config import TERMS, RewardConfig
from swarmctl.env.geometry import norm2

EDGE, OBS, GOAL, FOLLOW, STAGNATION, TIME, SPEED, REACHSTEP, TERMINATION, DTGO = range(len(TERMS))
_EVENT_TERMS = np.isin(np.arange(len(TERMS)), [REACHSTEP, TERMINATION, DTGO])  # also reach UAVs holding at the goal


@dataclass
class StepContext:
    """What the reward functions see of one step, all batched; lengths m, speeds m/s, angles rad.

    After the step: pos (n, N, 2), vel (n, N, 2), speed (n, N), dist_goal (n, N),
    heading_error (n, N) = wrap(psi - bearing to goal), obst_dist (n, N, M) centre distances,
    obst_radius (n, M), edge_dist (n, N, 4) distances to the four plane edges,
    slot_dist (n, K) = |P_k - Q_k|, leader_dist (n, K) = |P_k - L|, stagnation (n, N) = N_S,
    stagnating (n, N) bool, leader_of (n,) bool, t (n,) steps done.
    Events: valid (n, N) in the episode at step start (flying or holding), active (n, N) flying at step start, hit (n, N) obstacle collision this step, left (n, N)
    left the plane this step,
    arrived_now (n, N), arrived (n, N) after the step, arrive_step (n, N) (-1 if not),
    success (n,), leader_only (n,) case 2 of r_termination, ended (n,) episode terminated.
    tgo (n, N) remaining-time estimate of Eq. (16) in s (0 once arrived).
    dt the step (s); window_steps T_max in steps (= T_max / dt).
    """

    pos: np.ndarray
    vel: np.ndarray
    speed: np.ndarray
    dist_goal: np.ndarray
    heading_error: np.ndarray
    obst_dist: np.ndarray
    obst_radius: np.ndarray
    edge_dist: np.ndarray
    slot_dist: np.ndarray
    leader_dist: np.ndarray
    stagnation: np.ndarray
    stagnating: np.ndarray
    leader_of: np.ndarray
    t: np.ndarray
    valid: np.ndarray
    active: np.ndarray
    hit: np.ndarray
    left: np.ndarray
    arrived_now: np.ndarray
    arrived: np.ndarray
    arrive_step: np.ndarray
    success: np.ndarray
    leader_only: np.ndarray
    ended: np.ndarray
    tgo: np.ndarray
    dt: float
    window_steps: float


def per_role(leader: float, wingman: float, n_uavs: int) -> np.ndarray:
    """A (n_uavs,) array of a per-UAV coefficient: `leader` for UAV 0, `wingman` for the rest."""
    out = np.full(n_uavs, wingman)
    out[0] = leader
    return out


def _edge(c: StepContext, rc: RewardConfig) -> np.ndarray:
    """Eq. (6): C * sum over the four edges of max(0, (S - dist_d) / S); S, C halve inside D2.
    Leaving the plane costs the collision penalty P1 (the UAV is lost, as on a collision)."""
    n_uavs = c.pos.shape[1]
    s1 = per_role(rc.leader.boundary_threshold, rc.wingman.boundary_threshold, n_uavs)
    c1 = per_role(rc.leader.boundary_coef, rc.wingman.boundary_coef, n_uavs)
    near = c.dist_goal < rc.proximity_threshold
    s = np.where(near, 0.5 * s1, s1)
    coef = np.where(near, 0.5 * c1, c1)
    x = np.maximum(0.0, (s[..., None] - c.edge_dist) / s[..., None])
    p1 = per_role(rc.leader.collision_penalty, rc.wingman.collision_penalty, n_uavs)
    return np.where(c.left, p1, coef * (x[..., 0] + x[..., 1] + x[..., 2] + x[..., 3])) + 0.0


def _obstacle(c: StepContext, rc: RewardConfig) -> np.ndarray:
    """Eq. (7): P1 on collision, else sum over zones of (d_O - 3 R_O) / (20 R_O) inside 3 R_O."""
    n_uavs = c.pos.shape[1]
    p1 = per_role(rc.leader.collision_penalty, rc.wingman.collision_penalty, n_uavs)
    r = c.obst_radius[:, None, :]
    ramp = np.where(c.obst_dist <= 3.0 * r, (c.obst_dist - 3.0 * r) / (20.0 * r), 0.0).sum(axis=-1)
    return np.where(c.hit, p1, ramp) + 0.0


def _formation_on(c: StepContext) -> np.ndarray:
    """(n, 1) bool: the formation terms apply (the leader is not near a zone, crashed or arrived)."""
    return (~c.leader_of & ~c.arrived[:, 0] & ~c.hit[:, 0])[:, None]


def _reachstep(c: StepContext, rc: RewardConfig) -> np.ndarray:
    """Eq. (13): 200 - 20 |t_f,i - t_lead| (in s) when the pair (leader, wingman i) completes arrival."""
    both_now = c.arrived[:, 1:] & c.arrived[:, :1] & (c.arrived_now[:, 1:] | c.arrived_now[:, :1])
    gap = np.abs(c.arrive_step[:, 1:] - c.arrive_step[:, :1])
    pair = np.where(both_now & (gap < c.window_steps), rc.reachstep_max - rc.reachstep_slope * gap * c.dt, 0.0)
    out = np.zeros(c.pos.shape[:2])
    out[:, 0] = pair.sum(axis=1)
    out[:, 1:] = pair
    return out


def masac_ca_terms(c: StepContext, rc: RewardConfig) -> np.ndarray:
    """The MASAC-CA terms of Section 3.3, (n_envs, n_uavs, len(TERMS)), unweighted.

    Per-step terms apply to UAVs flying at the start of the step; reachstep, termination and
    dtgo also reach UAVs holding at the goal.
    """
    n, n_uavs = c.pos.shape[:2]
    terms = np.zeros((n, n_uavs, len(TERMS)))
    flying_after = c.active & ~c.hit & ~c.arrived_now

    terms[..., EDGE] = _edge(c, rc)
    terms[..., OBS] = _obstacle(c, rc)
    # Eq. (8): P on the arrival step, else -C2 |phi| with phi = psi - theta.
    p = per_role(rc.leader.goal_reward, rc.wingman.goal_reward, n_uavs)
    c2 = per_role(rc.leader.heading_coef, rc.wingman.heading_coef, n_uavs)
    terms[..., GOAL] = np.where(c.arrived_now, p, -c2 * np.abs(c.heading_error))
    # Eq. (9): C3 exp(-d_i^2 / 2 sigma^2) while the leader's of = 0 and win = 0.
    gauss = np.exp(-(c.slot_dist**2) / (2.0 * rc.formation_sigma**2))
    gauss = np.where(c.active[:, 1:] & ~c.hit[:, 1:], gauss, 0.0)
    formation_on = _formation_on(c)
    terms[:, 0, FOLLOW] = np.where(formation_on[:, 0], rc.leader.formation_coef * gauss.sum(axis=1), 0.0)
    terms[:, 1:, FOLLOW] = np.where(formation_on, rc.wingman.formation_coef * gauss, 0.0)
    # Eq. (10): -C4 N_S while the displacement stays below N_max.
    c4 = per_role(rc.leader.stagnation_coef, rc.wingman.stagnation_coef, n_uavs)
    terms[..., STAGNATION] = np.where(c.stagnating, -c4 * c.stagnation, 0.0)
    # Eq. (11): C5 per step while neither arrived nor crashed.
    c5 = per_role(rc.leader.time_coef, rc.wingman.time_coef, n_uavs)
    terms[..., TIME] = np.where(flying_after, c5, 0.0)
    # Eq. (12): count of wingmen within D3 whose velocity differs from the leader's by < C6.
    dv = norm2(c.vel[:, 1:] - c.vel[:, :1])
    h = (c.leader_dist <= rc.coordination_distance) & (dv < rc.speed_tolerance)
    h &= flying_after[:, 1:] & flying_after[:, :1]
    terms[:, 0, SPEED] = h.sum(axis=1)
    terms[:, 1:, SPEED] = h
    terms[..., REACHSTEP] = _reachstep(c, rc)
    # r_termination (leader): P2 - t on success, P3 - t if only the leader arrived.
    t = c.t.astype(float)
    term = np.where(c.success, rc.formation_reward - t, np.where(c.leader_only, rc.mission_reward - t, 0.0))
    terms[:, 0, TERMINATION] = np.where(c.ended, term, 0.0)
    # Eq. (16): -C7 |t_go,k - t_go,0| (clipped to tgo_cap seconds), t_go = 0 once arrived. It also
    # reaches a wingman holding at the goal while the leader flies: arriving early is no escape.
    dtgo = np.minimum(np.abs(c.tgo[:, 1:] - c.tgo[:, :1]), rc.tgo_cap)
    pending = c.valid[:, 1:] & ~c.hit[:, 1:] & ~(c.arrived[:, 1:] & c.arrived[:, :1])
    terms[:, 1:, DTGO] = np.where(pending, -rc.wingman.tgo_coef * dtgo, 0.0)

    terms *= c.active[..., None] | _EVENT_TERMS
    return terms


def masac_terms(c: StepContext, rc: RewardConfig) -> np.ndarray:
    """The baseline MASAC reward (Fang et al. 2024) in the same term columns, unweighted.

    Every UAV: `edge` and `obs` as MASAC-CA; `goal` = P on arrival, else -k d_G (goal-distance
    shaping). Wingmen also: `follow` = a constant reward within 50 px (500 m) of the leader,
    else -k l_i; `speed` = a bonus within that distance when |dv| < C6. No time coordination.
    """
    m = rc.masac
    n, n_uavs = c.pos.shape[:2]
    terms = np.zeros((n, n_uavs, len(TERMS)))
    terms[..., EDGE] = _edge(c, rc)
    terms[..., OBS] = _obstacle(c, rc)
    p = per_role(rc.leader.goal_reward, rc.wingman.goal_reward, n_uavs)
    terms[..., GOAL] = np.where(c.arrived_now, p, -m.goal_distance_coef * c.dist_goal)
    near = c.leader_dist <= m.formation_distance
    terms[:, 1:, FOLLOW] = np.where(near, m.formation_reward, -m.formation_distance_coef * c.leader_dist)
    dv = np.abs(c.speed[:, 1:] - c.speed[:, :1])
    terms[:, 1:, SPEED] = np.where(near & (dv < rc.speed_tolerance), m.speed_bonus, 0.0)
    terms *= c.active[..., None]
    return terms


def masac_ca_plus_terms(c: StepContext, rc: RewardConfig) -> np.ndarray:
    """masac-ca+ (not in the paper): the MASAC-CA terms, and each wingman's `follow` term also
    has a dense slot pull -slot_shaping * |P_k - Q_k| while formation is on, so the slot is
    findable from afar (the paper's exp(-d^2 / 2 sigma^2) vanishes beyond ~3 sigma = 450 m).
    With rc.slot_zone_gate the pull is also off for a wingman within 2 R_O of any zone's centre
    (the paper's `of` radius, tested on every zone): near a zone its slot may lie in it.
    """
    terms = masac_ca_terms(c, rc)
    pull = _formation_on(c) & c.active[:, 1:] & ~c.hit[:, 1:]  # (n, K)
    if rc.slot_zone_gate:  # with no zones (M = 0) the any() is False and nothing is gated
        pull &= ~(c.obst_dist[:, 1:, :] < 2.0 * c.obst_radius[:, None, :]).any(axis=-1)
    terms[:, 1:, FOLLOW] += np.where(pull, -rc.slot_shaping * c.slot_dist, 0.0)
    return terms


REWARD_FUNCTIONS = {"masac-ca": masac_ca_terms, "masac-ca+": masac_ca_plus_terms, "masac": masac_terms}
