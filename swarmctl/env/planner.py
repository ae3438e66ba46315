"""A local planner's safe heading for every UAV: the "relative-tgo-plan" observation (not in the paper).

The paper's observation shows one zone, the nearest; among ten zones a policy that sees one
at a time must plan a route it cannot see. This planner does that part for it, and the
actor only has to learn to follow (docs/model.md deviation 38, docs/learning.md session 30).
Each UAV's target (chosen by the caller, swarmctl.env.observations) is the goal for the
leader and, by env.plan_target, the goal or the leader for a wingman (either way the wingmen
learn nothing of their formation slots, as in MASAC-CA). From the bearing b to the target
the planner tries the headings b, b + 5 deg, b - 5 deg, b + 10 deg, ... round to b + 180 deg
and keeps the first it can fly clear of the zones: a turn the short way round at the UAV's
turn-rate limit and present speed (an arc of radius v / omega_max, tested as ARC_CHORDS
chords), then a straight ray of length clip(distance to target, PLAN_MIN_REACH, PLAN_REACH),
all of it `margin` (env.plan_margin) clear of every zone rim (zones where they are now),
ending inside the plane; with none such, the one that stays clearest (in squared distance).
A greedy vector-field-histogram step that knows the UAV's turn, decentralised (own state,
target, zone map), batched over environments, UAVs, headings and zones with no Python loop
(only over the ARC_CHORDS + 1 segments).

    heading = planned_heading(pos, heading, speed, turn_rate, target, zones, radius, plane=(W, H), margin=150.0, turn_cost=0.0)  # (k, N) rad

`time_to_zone` is the "relative-tgo-plan-ttc" observation's urgency (session 34): how long a
UAV that holds its heading and speed has before it comes within the margin of a rim.
"""

from __future__ import annotations

import numpy as np

from swarmctl.config import EnvConfig
from swarmctl.env.geometry import norm2, wrap_angle

PLAN_STEP = np.deg2rad(5.0)  # rad between candidate headings
PLAN_REACH = 2000.0  # m: longest ray tested
PLAN_MIN_REACH = 500.0  # m: shortest ray tested (a target close by still sees the zone behind it)
PLAN_MARGIN = EnvConfig.plan_margin  # m the flown turn and ray keep from every zone rim, by default (env.plan_margin)
ARC_CHORDS = 3  # the turn is tested as this many chords (at most 60 deg each: within 0.14 v / omega of the arc)
OFFSETS = np.array([0.0] + [s * i * PLAN_STEP for i in range(1, 36) for s in (1.0, -1.0)] + [np.pi], dtype=np.float32)  # (73,) rad, by |offset|


def time_to_zone(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, zones: np.ndarray, radius: np.ndarray, *,
                 margin: float = PLAN_MARGIN) -> np.ndarray:
    """Seconds (k, N) until each UAV, flying straight on at its heading and speed, comes within
    `margin` of a zone rim: 0 for a UAV already that close, +inf where its line misses every
    zone (or there are none). pos (k, N, 2) m; heading, speed (k, N) rad, m/s; zones (k, M, 2)
    centres in m; radius (k, M) m."""
    if zones.shape[1] == 0:
        return np.full(heading.shape, np.inf)
    rel = zones[:, None, :, :] - pos[:, :, None, :]  # (k, N, M, 2)
    along = rel[..., 0] * np.cos(heading)[..., None] + rel[..., 1] * np.sin(heading)[..., None]  # (k, N, M) m ahead
    keep2 = ((radius + margin) ** 2)[:, None, :]
    miss2 = rel[..., 0] ** 2 + rel[..., 1] ** 2 - along ** 2  # squared distance of each centre from the line
    half = np.sqrt(np.maximum(keep2 - miss2, 0.0))
    hit = (miss2 < keep2) & (along + half > 0.0)  # the line crosses the kept circle, not all of it behind
    dist = np.where(hit, np.maximum(along - half, 0.0), np.inf).min(axis=-1)  # (k, N) m
    return dist / np.maximum(speed, 1e-9)


def _slack(a: np.ndarray, b: np.ndarray, zones: np.ndarray, keep2: np.ndarray) -> np.ndarray:
    """min over zones of (squared closest approach - keep2) in m^2, (r, C), of the segments
    a -> b (r, C, 2) to the centres zones (r, M, 2); keep2 (r, M) = (radius + margin)^2.
    >= 0: the segment keeps the margin clear of every rim."""
    seg = b - a
    length = norm2(seg)  # (r, C)
    u = seg / np.maximum(length, 1e-6)[..., None]
    rx = zones[:, None, :, 0] - a[..., None, 0]  # (r, C, M)
    ry = zones[:, None, :, 1] - a[..., None, 1]
    along = u[..., None, 0] * rx + u[..., None, 1] * ry
    t = np.clip(along, 0.0, length[..., None])  # the closest point of each segment to each centre
    return (rx * rx + ry * ry - t * (2.0 * along - t) - keep2[:, None, :]).min(axis=-1)


def _scan(pos, heading, speed, turn_rate, target, zones, keep2, offsets, plane):
    """(free (r, C) bool, slack (r, C) m^2, candidate headings (r, C) rad) of r UAVs (rows of
    pos, target (r, 2); heading, speed, turn_rate (r,); zones (r, M, 2); keep2 (r, M)) for the
    headings bearing + offsets (C,)."""
    to_target = target - pos
    cand = np.arctan2(to_target[:, 1], to_target[:, 0])[:, None] + offsets  # (r, C)
    turn = wrap_angle(cand - heading[:, None])  # the short way round
    rho = (speed / turn_rate)[:, None] * np.where(turn >= 0.0, 1.0, -1.0)  # signed turn radius (r, C), m
    centre_x = pos[:, 0:1] - rho * np.sin(heading)[:, None]  # the turn's centre
    centre_y = pos[:, 1:2] + rho * np.cos(heading)[:, None]
    points = [np.broadcast_to(pos[:, None, :], cand.shape + (2,))]
    for j in range(1, ARC_CHORDS + 1):
        phi = heading[:, None] + turn * (j / ARC_CHORDS)
        points.append(np.stack([centre_x + rho * np.sin(phi), centre_y - rho * np.cos(phi)], axis=-1))
    reach = np.clip(norm2(to_target), PLAN_MIN_REACH, PLAN_REACH)[:, None, None]
    points.append(points[-1] + reach * np.stack([np.cos(cand), np.sin(cand)], axis=-1))
    end = points[-1]
    inside = (end[..., 0] >= 0.0) & (end[..., 0] <= plane[0]) & (end[..., 1] >= 0.0) & (end[..., 1] <= plane[1])
    if zones.shape[1] == 0:
        slack = np.full(cand.shape, np.inf, dtype=cand.dtype)
    else:
        slack = np.min([_slack(a, b, zones, keep2) for a, b in zip(points[:-1], points[1:])], axis=0)
    return inside & (slack >= 0.0), np.where(inside, slack, -np.inf), cand


def planned_heading(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, turn_rate: np.ndarray, target: np.ndarray,
                    zones: np.ndarray, radius: np.ndarray, *, plane: tuple[float, float], margin: float = PLAN_MARGIN,
                    turn_cost: float = 0.0) -> np.ndarray:
    """The planned heading (k, N) in rad (counter-clockwise from +x, not wrapped) of N UAVs in
    k environments.

    pos, target (k, N, 2) m; heading (k, N) rad; speed (k, N) m/s; turn_rate (N,) or (k, N) the
    turn-rate limits in rad/s; zones (k, M, 2) zone centres in m (zones parked far off the plane
    are never in the way); radius (k, M) m; plane (width, height) m; margin m from every rim.
    Computed in float32; the bearing itself is tested first and the other headings only for
    the UAVs it does not clear. With the bearing blocked, the clear heading nearest the
    bearing wins; `turn_cost` (rad per rad, env.plan_turn_cost) > 0 adds that much of each
    candidate's turn from the UAV's own heading to its distance from the bearing, so a UAV
    already turning to one side of a zone is not sent round the other side for a few degrees.
    """
    k, n = heading.shape
    f = np.float32
    turn_rate = np.broadcast_to(turn_rate, (k, n))
    pos, heading, speed, turn_rate, target = (np.asarray(x, dtype=f).reshape(k * n, *np.shape(x)[2:])
                                              for x in (pos, heading, speed, turn_rate, target))  # one row per UAV
    rows = (pos, heading, speed, turn_rate, target)
    zones_r = np.repeat(np.asarray(zones, dtype=f), n, axis=0)  # (k N, M, 2)
    keep2 = np.repeat(((radius + margin) ** 2).astype(f), n, axis=0)
    free, _, cand = _scan(*rows, zones_r, keep2, OFFSETS[:1], plane)
    plan = cand[:, 0].astype(np.float64)
    blocked = np.flatnonzero(~free[:, 0])
    if blocked.size:
        free, slack, cand = _scan(*(x[blocked] for x in rows), zones_r[blocked], keep2[blocked], OFFSETS, plane)
        cost = np.abs(OFFSETS) + turn_cost * np.abs(wrap_angle(cand - heading[blocked, None]))  # (b, C) rad
        best = np.argmin(np.where(free, cost, np.inf), axis=-1)  # ties: the first, +x before -x
        pick = np.where(free.any(axis=-1), best, np.argmax(slack, axis=-1))
        plan[blocked] = cand[np.arange(blocked.size), pick]
    return plan.reshape(k, n)
