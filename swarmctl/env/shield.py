"""A geofence shield: the autopilot overrides a commanded action that would fly into a zone.

Not in the paper (deviation 37, off by default). With `env.shield_horizon` H > 0 s, before
every step each flying UAV's commanded action (acceleration, turn rate) is held constant and
extrapolated H s ahead with the env's kinematics (Eq. 2: explicit Euler, speeds clipped to the
role's range) against every zone (moving ones at their velocity) and the plane's edges. If that
path keeps `env.shield_margin` m clear of every zone rim and inside the plane, the action is
flown unchanged. Otherwise the shield tries a fixed set of motion primitives (the commanded
acceleration or full braking, each with nine turn rates from -1 to 1) and flies the safe one
closest to the command (|turn change| + |acceleration change| / 2); if none is safe, the one
that stays clearest. Each UAV uses only its own state and the zone map, so execution stays
decentralised; there is no loop over environments or UAVs (only over the look-ahead steps).

    a = shield_actions(env, a)   # a (n, N, 2) in [-1, 1] -> (n, N, 2)
"""

from __future__ import annotations

import math

import numpy as np

from swarmctl.env.geometry import segment_distance

TURNS = np.linspace(-1.0, 1.0, 9)  # the primitives' turn commands (fractions of the role's turn-rate limit)
SUBSTEP = 0.25  # s: the look-ahead's step is the multiple of the env's dt nearest this (at least dt)


def primitives(a: np.ndarray) -> np.ndarray:
    """The candidate actions of UAVs with commands `a` (k, 2): (k, C, 2), C = 1 + 2 x 9; candidate 0
    is the command itself, then the command's acceleration and full braking (-1), each with every
    turn in TURNS."""
    k = a.shape[0]
    acc = np.stack([a[:, 0], np.full(k, -1.0)], axis=1)  # (k, 2)
    grid = np.stack(np.broadcast_arrays(acc[:, :, None], TURNS[None, None, :]), axis=-1).reshape(k, -1, 2)
    return np.concatenate([a[:, None, :], grid], axis=1)


def clearance(cand: np.ndarray, pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, limits: np.ndarray,
              zones: np.ndarray, zone_vel: np.ndarray, radius: np.ndarray, *, plane: tuple[float, float],
              dt: float, horizon: float) -> np.ndarray:
    """Smallest clearance (m) over the look-ahead of k UAVs flying each of C constant actions.

    cand (k, C, 2) actions in [-1, 1]; pos (k, 2) m; heading (k,) rad; speed (k,) m/s; limits (k, 4):
    speed_min, speed_max (m/s), accel_max (m/s^2), turn_rate_max (rad/s); zones (k, M, 2) m,
    zone_vel (k, M, 2) m/s, radius (k, M) m; plane (width, height) m; dt, horizon s.
    Returns (k, C): min over the swept look-ahead segments of the distance to the nearest zone rim
    and to the nearest plane edge (negative: inside a zone or off the plane).
    """
    h = dt * max(1, round(SUBSTEP / dt))
    steps = max(1, math.ceil(horizon / h - 1e-9))
    p = np.broadcast_to(pos[:, None, :], cand.shape).copy()
    hd = np.broadcast_to(heading[:, None], cand.shape[:2]).copy()
    v = np.broadcast_to(speed[:, None], cand.shape[:2]).copy()
    dv = cand[..., 0] * limits[:, None, 2] * h
    dh = cand[..., 1] * limits[:, None, 3] * h
    width, height = plane
    best = np.full(cand.shape[:2], np.inf)
    z0 = zones[:, None, :, :]  # (k, 1, M, 2)
    zv = zone_vel[:, None, :, :]
    for s in range(steps):
        q = p.copy()
        q[..., 0] += v * h * np.cos(hd)
        q[..., 1] += v * h * np.sin(hd)
        rim = segment_distance(p[:, :, None, :] - (z0 + zv * (s * h)), q[:, :, None, :] - (z0 + zv * ((s + 1) * h)))
        zone_gap = (rim - radius[:, None, :]).min(axis=-1) if zones.shape[1] else np.full(cand.shape[:2], np.inf)
        edge_gap = np.minimum(np.minimum(q[..., 0], width - q[..., 0]), np.minimum(q[..., 1], height - q[..., 1]))
        best = np.minimum(best, np.minimum(zone_gap, edge_gap))
        p = q
        v = np.clip(v + dv, limits[:, None, 0], limits[:, None, 1])
        hd = hd + dh
    return best


def shield_actions(env, a: np.ndarray) -> np.ndarray:
    """The actions (n, N, 2) in [-1, 1] the shield lets `env` (a SwarmEnv, before its step) fly for
    commands `a` (n, N, 2) in [-1, 1], in the episodes it shields (`env.shielded`, (n,) bool:
    all, or a share `env.shield_fraction` drawn per episode) and for the UAVs of
    `env.cfg.shield_roles` ("all", "leader": UAV 0 only, "wingmen": UAVs 1..K); `a` itself
    when it changes nothing."""
    cfg = env.cfg
    flying = env.alive & ~env.arrived & (env.shielded & ~env.done)[:, None]
    if cfg.shield_roles == "leader":
        flying[:, 1:] = False  # `flying` is a fresh array
    elif cfg.shield_roles == "wingmen":
        flying[:, 0] = False
    e, u = np.nonzero(flying)
    if e.size == 0:
        return a
    limits = np.stack([env.speed_min, env.speed_max, env.accel_max, env.turn_max], axis=-1)[u]  # (k, 4)
    args = (env.pos[e, u], env.heading[e, u], env.speed[e, u], limits, env.obst_pos[e],
            env.obst_vel[e] if cfg.obstacle_speed > 0 else np.zeros_like(env.obst_pos[e]), env.obst_radius[e])
    kw = dict(plane=(cfg.width, cfg.height), dt=cfg.dt, horizon=cfg.shield_horizon)
    own = a[e, u]
    unsafe = clearance(own[:, None, :], *args, **kw)[:, 0] < cfg.shield_margin
    if not unsafe.any():
        return a
    rows = np.flatnonzero(unsafe)
    cand = primitives(own[rows])  # (r, C, 2)
    gap = clearance(cand, *(x[rows] for x in args), **kw)
    cost = np.abs(cand[..., 1] - own[rows, None, 1]) + 0.5 * np.abs(cand[..., 0] - own[rows, None, 0])
    score = np.where(gap >= cfg.shield_margin, cost, 1e9 - gap)  # safe and closest, else clearest
    pick = cand[np.arange(rows.size), score.argmin(axis=1)]
    out = a.copy()
    out[e[rows], u[rows]] = pick
    return out
